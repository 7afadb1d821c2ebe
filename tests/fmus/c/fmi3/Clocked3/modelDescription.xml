<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Clocked3" instantiationToken="{pvi-cosim-test-clocked3-1}"
    description="pvi-cosim test FMU: a step at a known time" generationTool="pvi-cosim tests"
    variableNamingConvention="flat">
  <CoSimulation modelIdentifier="Clocked3" canHandleVariableCommunicationStepSize="true" hasEventMode="true"/>
  <UnitDefinitions><Unit name="s"><BaseUnit s="1"/></Unit></UnitDefinitions>
  <LogCategories><Category name="logEvents"/><Category name="logStatusError"/></LogCategories>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.1"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous" unit="s"/>
    <Float64 name="t_event" valueReference="1" causality="parameter" variability="fixed" start="0.5" unit="s"/>
    <Float64 name="y" valueReference="2" causality="output" variability="discrete"/>
    <Boolean name="fired" valueReference="3" causality="output" variability="discrete"/>
    <Clock name="tick" valueReference="4" causality="input" variability="discrete" intervalVariability="constant" intervalDecimal="0.1"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="2"/><Output valueReference="3"/>
    <InitialUnknown valueReference="2"/><InitialUnknown valueReference="3"/>
  </ModelStructure>
</fmiModelDescription>
