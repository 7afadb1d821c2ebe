<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Array3" instantiationToken="{pvi-cosim-test-array3-1}"
    description="pvi-cosim test FMU: array outputs of fixed size and one sized by a structural parameter"
    generationTool="pvi-cosim tests" variableNamingConvention="structured">
  <CoSimulation modelIdentifier="Array3" canHandleVariableCommunicationStepSize="true"/>
  <LogCategories><Category name="logEvents"/><Category name="logStatusError"/></LogCategories>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.1"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Float64 name="y" valueReference="1" causality="output" variability="continuous"><Dimension start="3"/></Float64>
    <Int32 name="n" valueReference="4" causality="output" variability="discrete"><Dimension start="2"/></Int32>
    <UInt64 name="nz" valueReference="6" causality="structuralParameter" variability="fixed" start="2"/>
    <Float64 name="z" valueReference="7" causality="output" variability="continuous"><Dimension valueReference="6"/></Float64>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="1"/>
    <Output valueReference="4"/>
    <Output valueReference="7"/>
    <InitialUnknown valueReference="1"/>
    <InitialUnknown valueReference="4"/>
    <InitialUnknown valueReference="7"/>
  </ModelStructure>
</fmiModelDescription>
