<!DOCTYPE qgis PUBLIC 'http://mrcc.com/qgis.dtd' 'SYSTEM'>
<!-- ForestFuel surface and terrain models: a hypsometric ramp, low green to high brown, in
     metres; stretched to the layer's own range when loaded (styles.stretch_ramp). -->
<qgis version="3.22.0" styleCategories="Symbology">
  <pipe>
    <rasterrenderer type="singlebandpseudocolor" band="1" opacity="1" alphaBand="-1" classificationMin="0" classificationMax="1" nodataColor="">
      <minMaxOrigin>
        <limits>MinMax</limits>
        <extent>WholeRaster</extent>
        <statAccuracy>Exact</statAccuracy>
      </minMaxOrigin>
      <rastershader>
        <colorrampshader colorRampType="INTERPOLATED" classificationMode="1" minimumValue="0" maximumValue="1" clip="0" labelPrecision="1">
          <item value="0" color="#1a9641" alpha="255" label="0 m"/>
          <item value="0.25" color="#a6d96a" alpha="255" label="0.25 m"/>
          <item value="0.5" color="#ffffbf" alpha="255" label="0.5 m"/>
          <item value="0.75" color="#fdae61" alpha="255" label="0.75 m"/>
          <item value="1" color="#a6611a" alpha="255" label="1 m"/>
          <rampLegendSettings orientation="2" direction="0" prefix="" suffix=" m" useContinuousLegend="1" maximumLabel="" minimumLabel=""/>
        </colorrampshader>
      </rastershader>
    </rasterrenderer>
    <brightnesscontrast contrast="0" gamma="1" brightness="0"/>
    <huesaturation saturation="0" grayscaleMode="0" colorizeOn="0" invertColors="0"/>
    <rasterresampler maxOversampling="2"/>
  </pipe>
</qgis>
