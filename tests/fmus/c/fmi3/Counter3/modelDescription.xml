<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Counter3" instantiationToken="{pvi-cosim-test-counter3-1}"
    description="pvi-cosim test FMU: an Int32 counter" generationTool="pvi-cosim tests"
    variableNamingConvention="flat">
  <CoSimulation modelIdentifier="Counter3" canHandleVariableCommunicationStepSize="true"/>
  <LogCategories><Category name="logEvents"/><Category name="logStatusError"/></LogCategories>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.1"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Int32 name="count" valueReference="1" causality="output" variability="discrete" initial="exact" start="0"/>
    <Int32 name="increment" valueReference="2" causality="parameter" variability="fixed" start="1"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="1"/>
  </ModelStructure>
</fmiModelDescription>
