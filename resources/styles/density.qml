<!DOCTYPE qgis PUBLIC 'http://mrcc.com/qgis.dtd' 'SYSTEM'>
<!-- ForestFuel point density: points per cell, white (none) to dark blue; stretched to the
     layer's own range when loaded (styles.stretch_ramp). -->
<qgis version="3.22.0" styleCategories="Symbology">
  <pipe>
    <rasterrenderer type="singlebandpseudocolor" band="1" opacity="1" alphaBand="-1" classificationMin="0" classificationMax="1" nodataColor="">
      <minMaxOrigin>
        <limits>MinMax</limits>
        <extent>WholeRaster</extent>
        <statAccuracy>Exact</statAccuracy>
      </minMaxOrigin>
      <rastershader>
        <colorrampshader colorRampType="INTERPOLATED" classificationMode="1" minimumValue="0" maximumValue="1" clip="0" labelPrecision="0">
          <item value="0" color="#f7fbff" alpha="255" label="0 points"/>
          <item value="0.5" color="#6baed6" alpha="255" label="0.5 points"/>
          <item value="1" color="#08306b" alpha="255" label="1 points"/>
          <rampLegendSettings orientation="2" direction="0" prefix="" suffix=" points" useContinuousLegend="1" maximumLabel="" minimumLabel=""/>
        </colorrampshader>
      </rastershader>
    </rasterrenderer>
    <brightnesscontrast contrast="0" gamma="1" brightness="0"/>
    <huesaturation saturation="0" grayscaleMode="0" colorizeOn="0" invertColors="0"/>
    <rasterresampler maxOversampling="2"/>
  </pipe>
</qgis>
