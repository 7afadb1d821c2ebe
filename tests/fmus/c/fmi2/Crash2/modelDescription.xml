<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Crash2" guid="{pvi-cosim-test-crash2-1}"
    description="pvi-cosim test FMU: crashes, aborts, exits or hangs at a chosen time" generationTool="pvi-cosim tests"
    variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="Crash2" canHandleVariableCommunicationStepSize="true"/>
  <LogCategories><Category name="logEvents"/><Category name="logStatusError"/></LogCategories>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.1"/>
  <ModelVariables>
    <ScalarVariable name="u" valueReference="0" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="1" causality="output" variability="continuous" initial="exact"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="at_time" valueReference="2" causality="parameter" variability="fixed" description="the first step starting at or after this time misbehaves"><Real start="0.5"/></ScalarVariable>
    <ScalarVariable name="mode" valueReference="3" causality="parameter" variability="fixed" description="0 behave, 1 segfault, 2 abort, 3 exit(3), 4 hang"><Integer start="0"/></ScalarVariable>
    <ScalarVariable name="phase" valueReference="4" causality="parameter" variability="fixed" description="0 in doStep, 1 in fmi2ExitInitializationMode"><Integer start="0"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="2"/></Outputs>
  </ModelStructure>
</fmiModelDescription>
