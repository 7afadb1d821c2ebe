<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Dahlquist3" instantiationToken="{pvi-cosim-test-dahlquist3-me-1}"
    description="pvi-cosim test FMU: Dahlquist's test equation x' = -k x" generationTool="pvi-cosim tests" variableNamingConvention="flat">
  <ModelExchange modelIdentifier="Dahlquist3" needsCompletedIntegratorStep="false"/>
  <LogCategories><Category name="logEvents"/></LogCategories>
  <DefaultExperiment startTime="0" stopTime="10" tolerance="1e-6"/>
  <ModelVariables>
    <Float64 name="time" valueReference="100" causality="independent" variability="continuous"/>
    <Float64 name="x" valueReference="0" causality="output" variability="continuous" initial="calculated"/>
    <Float64 name="der(x)" valueReference="1" causality="local" variability="continuous" derivative="0"/>
    <Float64 name="k" valueReference="2" causality="parameter" variability="fixed" start="1"/>
    <Float64 name="x0" valueReference="3" causality="parameter" variability="fixed" start="1"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="0" dependencies=""/>
    <ContinuousStateDerivative valueReference="1" dependencies="0"/>
    <InitialUnknown valueReference="0" dependencies="3"/><InitialUnknown valueReference="1" dependencies="2 3"/>
  </ModelStructure>
</fmiModelDescription>
