<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Terminate3" instantiationToken="{pvi-cosim-test-terminate3-1}"
    description="pvi-cosim test FMU: ends the simulation at t_end (terminateSimulation)" generationTool="pvi-cosim tests"
    variableNamingConvention="flat">
  <CoSimulation modelIdentifier="Terminate3" canHandleVariableCommunicationStepSize="true"/>
  <LogCategories><Category name="logEvents"/><Category name="logStatusError"/></LogCategories>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.1"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Int32 name="count" valueReference="1" causality="output" variability="discrete" initial="exact" start="0"/>
    <Float64 name="t_end" valueReference="2" causality="parameter" variability="fixed" start="0.35"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="1"/>
  </ModelStructure>
</fmiModelDescription>
