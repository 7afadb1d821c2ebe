<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Integrator2" guid="{pvi-cosim-test-integrator2-me-1}"
    description="pvi-cosim test FMU: x' = u, y = x + offset" generationTool="pvi-cosim tests"
    variableNamingConvention="flat" numberOfEventIndicators="0">
  <ModelExchange modelIdentifier="Integrator2" completedIntegratorStepNotNeeded="true"/>
  <LogCategories><Category name="logEvents"/></LogCategories>
  <DefaultExperiment startTime="0" stopTime="1"/>
  <ModelVariables>
    <ScalarVariable name="x" valueReference="0" causality="local" variability="continuous" initial="exact"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="der(x)" valueReference="1" causality="local" variability="continuous"><Real derivative="1"/></ScalarVariable>
    <ScalarVariable name="u" valueReference="2" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="3" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="offset" valueReference="4" causality="input" variability="discrete"><Integer start="0"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="4" dependencies="1 5"/></Outputs>
    <Derivatives><Unknown index="2" dependencies="3"/></Derivatives>
    <InitialUnknowns><Unknown index="2" dependencies="3"/><Unknown index="4" dependencies="1 5"/></InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
