<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Feedthrough2" guid="{pvi-cosim-test-feedthrough2-1}"
    description="pvi-cosim test FMU: feedthrough of every FMI 2.0 type" generationTool="pvi-cosim tests"
    variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="Feedthrough2" canHandleVariableCommunicationStepSize="true"/>
  <UnitDefinitions>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="kg.m/s2"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="m"><BaseUnit m="1"/></Unit>
  </UnitDefinitions>
  <TypeDefinitions>
    <SimpleType name="Mode">
      <Enumeration>
        <Item name="off" value="1"/>
        <Item name="low" value="2"/>
        <Item name="high" value="3"/>
      </Enumeration>
    </SimpleType>
  </TypeDefinitions>
  <LogCategories>
    <Category name="logEvents"/>
    <Category name="logStatusError"/>
  </LogCategories>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.1" tolerance="1e-6"/>
  <ModelVariables>
    <ScalarVariable name="real_in" valueReference="0" causality="input" variability="continuous"><Real start="0" unit="N"/></ScalarVariable>
    <ScalarVariable name="real_out" valueReference="1" causality="output" variability="continuous"><Real unit="kg.m/s2"/></ScalarVariable>
    <ScalarVariable name="int_in" valueReference="2" causality="input" variability="discrete"><Integer start="0"/></ScalarVariable>
    <ScalarVariable name="int_out" valueReference="3" causality="output" variability="discrete"><Integer/></ScalarVariable>
    <ScalarVariable name="bool_in" valueReference="4" causality="input" variability="discrete"><Boolean start="false"/></ScalarVariable>
    <ScalarVariable name="bool_out" valueReference="5" causality="output" variability="discrete"><Boolean/></ScalarVariable>
    <ScalarVariable name="enum_in" valueReference="6" causality="input" variability="discrete"><Enumeration declaredType="Mode" start="1"/></ScalarVariable>
    <ScalarVariable name="enum_out" valueReference="7" causality="output" variability="discrete"><Enumeration declaredType="Mode"/></ScalarVariable>
    <ScalarVariable name="p_real" valueReference="8" causality="parameter" variability="fixed"><Real start="0.5"/></ScalarVariable>
    <ScalarVariable name="p_int" valueReference="9" causality="parameter" variability="fixed"><Integer start="3"/></ScalarVariable>
    <ScalarVariable name="p_bool" valueReference="10" causality="parameter" variability="fixed"><Boolean start="false"/></ScalarVariable>
    <ScalarVariable name="p_string" valueReference="11" causality="parameter" variability="fixed"><String start="abc"/></ScalarVariable>
    <ScalarVariable name="p_enum" valueReference="12" causality="parameter" variability="fixed"><Enumeration declaredType="Mode" start="2"/></ScalarVariable>
    <ScalarVariable name="echo_real" valueReference="13" causality="output" variability="discrete"><Real/></ScalarVariable>
    <ScalarVariable name="echo_int" valueReference="14" causality="output" variability="discrete"><Integer/></ScalarVariable>
    <ScalarVariable name="echo_bool" valueReference="15" causality="output" variability="discrete"><Boolean/></ScalarVariable>
    <ScalarVariable name="string_len" valueReference="16" causality="output" variability="discrete"><Integer/></ScalarVariable>
    <ScalarVariable name="echo_enum" valueReference="17" causality="output" variability="discrete"><Enumeration declaredType="Mode"/></ScalarVariable>
    <ScalarVariable name="fail_at" valueReference="18" causality="parameter" variability="fixed" description="a step starting at or after this time fails (negative: never)"><Real start="-1"/></ScalarVariable>
    <ScalarVariable name="len_in" valueReference="19" causality="input" variability="continuous"><Real start="0" unit="m"/></ScalarVariable>
    <ScalarVariable name="len_out" valueReference="20" causality="output" variability="continuous"><Real unit="m"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="2"/><Unknown index="4"/><Unknown index="6"/><Unknown index="8"/>
      <Unknown index="14"/><Unknown index="15"/><Unknown index="16"/><Unknown index="17"/><Unknown index="18"/><Unknown index="21"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="2"/><Unknown index="4"/><Unknown index="6"/><Unknown index="8"/>
      <Unknown index="14"/><Unknown index="15"/><Unknown index="16"/><Unknown index="17"/><Unknown index="18"/><Unknown index="21"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
