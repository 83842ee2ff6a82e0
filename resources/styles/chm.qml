<!DOCTYPE qgis PUBLIC 'http://mrcc.com/qgis.dtd' 'SYSTEM'>
<!-- ForestFuel canopy height model: light (ground) to dark (the tallest trees), in greys so that
     crowns coloured by species or fuel stand out on it. The plugin stretches the ramp to the
     layer's own height range when it loads it (styles.stretch_ramp). -->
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
          <item value="0" color="#f7f7f7" alpha="255" label="0 m"/>
          <item value="0.25" color="#d9d9d9" alpha="255" label="0.25 m"/>
          <item value="0.5" color="#969696" alpha="255" label="0.5 m"/>
          <item value="0.75" color="#525252" alpha="255" label="0.75 m"/>
          <item value="1" color="#1a1a1a" alpha="255" label="1 m"/>
          <rampLegendSettings orientation="2" direction="0" prefix="" suffix=" m" useContinuousLegend="1" maximumLabel="" minimumLabel=""/>
        </colorrampshader>
      </rastershader>
    </rasterrenderer>
    <brightnesscontrast contrast="0" gamma="1" brightness="0"/>
    <huesaturation saturation="0" grayscaleMode="0" colorizeOn="0" invertColors="0"/>
    <rasterresampler maxOversampling="2"/>
  </pipe>
</qgis>
