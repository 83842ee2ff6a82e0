<!DOCTYPE qgis PUBLIC 'http://mrcc.com/qgis.dtd' 'SYSTEM'>
<!-- ForestFuel treetops: a small yellow dot at each tree's highest point, labelled with its height
     at 1:500 and closer; field names in words, heights to the cm. -->
<qgis version="3.22.0" styleCategories="Symbology|Labeling|Fields|Forms" labelsEnabled="1">
  <renderer-v2 type="singleSymbol" symbollevels="0" forceraster="0" enableorderby="0">
    <symbols>
      <symbol type="marker" name="0" alpha="1" clip_to_extent="1" force_rhr="0">
        <layer class="SimpleMarker" enabled="1" pass="0" locked="0">
          <Option type="Map">
            <Option type="QString" name="name" value="circle"/>
            <Option type="QString" name="color" value="255,235,59,255"/>
            <Option type="QString" name="outline_color" value="33,33,33,255"/>
            <Option type="QString" name="outline_width" value="0.3"/>
            <Option type="QString" name="outline_width_unit" value="MM"/>
            <Option type="QString" name="size" value="1.6"/>
            <Option type="QString" name="size_unit" value="MM"/>
          </Option>
        </layer>
      </symbol>
    </symbols>
  </renderer-v2>
  <labeling type="simple">
    <settings calloutType="simple">
      <text-style fieldName="format_number(&quot;height_m&quot;, 1) || ' m'" isExpression="1" fontSize="6.5" fontSizeUnit="Point" textColor="33,33,33,255" textOpacity="1">
        <text-buffer bufferDraw="1" bufferSize="0.6" bufferSizeUnits="MM" bufferColor="255,255,255,220" bufferOpacity="1"/>
      </text-style>
      <placement placement="0" dist="0.8" distUnits="MM" priority="4"/>
      <!-- scaleMax is QGIS's minimumScale: labels show only at 1:500 and closer -->
      <rendering scaleVisibility="1" scaleMin="0" scaleMax="500" obstacle="0" drawLabels="1"/>
    </settings>
  </labeling>
  <fieldConfiguration>
    <field name="height_m" configurationFlags="None">
      <editWidget type="Range">
        <config>
          <Option type="Map">
            <Option type="bool" name="AllowNull" value="true"/>
            <Option type="double" name="Max" value="1e+09"/>
            <Option type="double" name="Min" value="-1e+09"/>
            <Option type="int" name="Precision" value="2"/>
            <Option type="double" name="Step" value="0.01"/>
            <Option type="QString" name="Style" value="SpinBox"/>
          </Option>
        </config>
      </editWidget>
    </field>
  </fieldConfiguration>
  <aliases>
    <alias index="0" field="tree_id" name="Tree"/>
    <alias index="1" field="height_m" name="Height (m)"/>
  </aliases>
</qgis>
