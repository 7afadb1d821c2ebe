<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Integrator3" instantiationToken="{pvi-cosim-test-integrator3-me-1}"
    description="pvi-cosim test FMU: x' = u, y = x + offset" generationTool="pvi-cosim tests" variableNamingConvention="flat">
  <ModelExchange modelIdentifier="Integrator3" needsCompletedIntegratorStep="false"/>
  <LogCategories><Category name="logEvents"/></LogCategories>
  <DefaultExperiment startTime="0" stopTime="1"/>
  <ModelVariables>
    <Float64 name="time" valueReference="100" causality="independent" variability="continuous"/>
    <Float64 name="x" valueReference="0" causality="local" variability="continuous" initial="exact" start="0"/>
    <Float64 name="der(x)" valueReference="1" causality="local" variability="continuous" derivative="0"/>
    <Float64 name="u" valueReference="2" causality="input" variability="continuous" start="0"/>
    <Float64 name="y" valueReference="3" causality="output" variability="continuous" initial="calculated"/>
    <Int32 name="offset" valueReference="4" causality="input" variability="discrete" start="0"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="3" dependencies="0 4"/>
    <ContinuousStateDerivative valueReference="1" dependencies="2"/>
    <InitialUnknown valueReference="1" dependencies="2"/><InitialUnknown valueReference="3" dependencies="0 4"/>
  </ModelStructure>
</fmiModelDescription>
