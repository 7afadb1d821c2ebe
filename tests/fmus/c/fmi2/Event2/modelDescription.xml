<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Event2" guid="{pvi-cosim-test-event2-1}"
    description="pvi-cosim test FMU: a step at a known time" generationTool="pvi-cosim tests"
    variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="Event2" canHandleVariableCommunicationStepSize="true"/>
  <UnitDefinitions><Unit name="s"><BaseUnit s="1"/></Unit></UnitDefinitions>
  <LogCategories><Category name="logEvents"/><Category name="logStatusError"/></LogCategories>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.1"/>
  <ModelVariables>
    <ScalarVariable name="t_event" valueReference="0" causality="parameter" variability="fixed"><Real start="0.5" unit="s"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="1" causality="output" variability="discrete"><Real/></ScalarVariable>
    <ScalarVariable name="fired" valueReference="2" causality="output" variability="discrete"><Boolean/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="2"/><Unknown index="3"/></Outputs>
    <InitialUnknowns><Unknown index="2"/><Unknown index="3"/></InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
