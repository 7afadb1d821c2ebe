<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="BouncingBall3" instantiationToken="{pvi-cosim-test-bouncingball3-me-1}"
    description="pvi-cosim test FMU: a bouncing ball (state events)" generationTool="pvi-cosim tests" variableNamingConvention="flat">
  <ModelExchange modelIdentifier="BouncingBall3" needsCompletedIntegratorStep="false"/>
  <LogCategories><Category name="logEvents"/></LogCategories>
  <DefaultExperiment startTime="0" stopTime="2" tolerance="1e-6"/>
  <ModelVariables>
    <Float64 name="time" valueReference="100" causality="independent" variability="continuous"/>
    <Float64 name="h" valueReference="0" causality="output" variability="continuous" initial="exact" start="1"/>
    <Float64 name="der(h)" valueReference="1" causality="local" variability="continuous" derivative="0"/>
    <Float64 name="v" valueReference="2" causality="output" variability="continuous" initial="exact" start="0" reinit="true"/>
    <Float64 name="der(v)" valueReference="3" causality="local" variability="continuous" derivative="2"/>
    <Float64 name="g" valueReference="4" causality="parameter" variability="fixed" start="9.81"/>
    <Float64 name="e" valueReference="5" causality="parameter" variability="tunable" start="0.7"/>
    <Int32 name="bounces" valueReference="6" causality="output" variability="discrete" initial="exact" start="0"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="0" dependencies=""/><Output valueReference="2" dependencies=""/><Output valueReference="6" dependencies=""/>
    <ContinuousStateDerivative valueReference="1" dependencies="2"/><ContinuousStateDerivative valueReference="3" dependencies=""/>
    <InitialUnknown valueReference="1"/><InitialUnknown valueReference="3"/>
    <EventIndicator valueReference="0"/>
  </ModelStructure>
</fmiModelDescription>
