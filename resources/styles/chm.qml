<!DOCTYPE qgis PUBLIC 'http://mrcc.com/qgis.dtd' 'SYSTEM'>
<!-- ForestFuel canopy height model: a fixed height ramp in metres, so that scenes compare.
     Below 2 m (the canopy threshold) is ground; 35 m and above share the darkest green. -->
<qgis version="3.22.0" styleCategories="Symbology">
  <pipe>
    <rasterrenderer type="singlebandpseudocolor" band="1" opacity="1" alphaBand="-1" classificationMin="0" classificationMax="35" nodataColor="">
      <minMaxOrigin>
        <limits>None</limits>
        <extent>WholeRaster</extent>
        <statAccuracy>Estimated</statAccuracy>
      </minMaxOrigin>
      <rastershader>
        <colorrampshader colorRampType="INTERPOLATED" classificationMode="1" minimumValue="0" maximumValue="35" clip="0" labelPrecision="0">
          <item value="0" color="#efe6d0" alpha="255" label="0 m (ground)"/>
          <item value="2" color="#d9f0a3" alpha="255" label="2 m"/>
          <item value="5" color="#addd8e" alpha="255" label="5 m"/>
          <item value="10" color="#78c679" alpha="255" label="10 m"/>
          <item value="15" color="#41ab5d" alpha="255" label="15 m"/>
          <item value="20" color="#238443" alpha="255" label="20 m"/>
          <item value="27" color="#006837" alpha="255" label="27 m"/>
          <item value="35" color="#00391c" alpha="255" label="35 m"/>
          <rampLegendSettings orientation="2" direction="0" prefix="" suffix=" m" useContinuousLegend="1" maximumLabel="" minimumLabel=""/>
        </colorrampshader>
      </rastershader>
    </rasterrenderer>
    <brightnesscontrast contrast="0" gamma="1" brightness="0"/>
    <huesaturation saturation="0" grayscaleMode="0" colorizeOn="0" invertColors="0"/>
    <rasterresampler maxOversampling="2"/>
  </pipe>
</qgis>
