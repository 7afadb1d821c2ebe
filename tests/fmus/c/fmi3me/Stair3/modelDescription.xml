<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Stair3" instantiationToken="{pvi-cosim-test-stair3-me-1}"
    description="pvi-cosim test FMU: a counter stepping up at time events" generationTool="pvi-cosim tests" variableNamingConvention="flat">
  <ModelExchange modelIdentifier="Stair3" needsCompletedIntegratorStep="false"/>
  <LogCategories><Category name="logEvents"/></LogCategories>
  <DefaultExperiment startTime="0" stopTime="10"/>
  <ModelVariables>
    <Float64 name="time" valueReference="100" causality="independent" variability="continuous"/>
    <Int32 name="counter" valueReference="0" causality="output" variability="discrete" initial="exact" start="0"/>
    <Float64 name="period" valueReference="1" causality="parameter" variability="fixed" start="1"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="0" dependencies=""/>
  </ModelStructure>
</fmiModelDescription>
