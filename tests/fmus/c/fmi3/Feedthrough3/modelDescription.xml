<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Feedthrough3" instantiationToken="{pvi-cosim-test-feedthrough3-1}"
    description="pvi-cosim test FMU: feedthrough of every FMI 3.0 type" generationTool="pvi-cosim tests"
    variableNamingConvention="flat">
  <CoSimulation modelIdentifier="Feedthrough3" canHandleVariableCommunicationStepSize="true"/>
  <UnitDefinitions>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="kg.m/s2"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="mm"><BaseUnit m="1" factor="0.001"/></Unit>
  </UnitDefinitions>
  <TypeDefinitions>
    <EnumerationType name="Mode">
      <Item name="off" value="1"/>
      <Item name="low" value="2"/>
      <Item name="high" value="3"/>
    </EnumerationType>
  </TypeDefinitions>
  <LogCategories>
    <Category name="logEvents"/>
    <Category name="logStatusError"/>
  </LogCategories>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.1" tolerance="1e-6"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous" unit="s"/>
    <Float32 name="f32_in" valueReference="1" causality="input" variability="continuous" start="0"/>
    <Float32 name="f32_out" valueReference="2" causality="output" variability="continuous"/>
    <Float64 name="f64_in" valueReference="3" causality="input" variability="continuous" start="0" unit="N"/>
    <Float64 name="f64_out" valueReference="4" causality="output" variability="continuous" unit="kg.m/s2"/>
    <Int8 name="i8_in" valueReference="5" causality="input" variability="discrete" start="0"/>
    <Int8 name="i8_out" valueReference="6" causality="output" variability="discrete"/>
    <UInt8 name="u8_in" valueReference="7" causality="input" variability="discrete" start="0"/>
    <UInt8 name="u8_out" valueReference="8" causality="output" variability="discrete"/>
    <Int16 name="i16_in" valueReference="9" causality="input" variability="discrete" start="0"/>
    <Int16 name="i16_out" valueReference="10" causality="output" variability="discrete"/>
    <UInt16 name="u16_in" valueReference="11" causality="input" variability="discrete" start="0"/>
    <UInt16 name="u16_out" valueReference="12" causality="output" variability="discrete"/>
    <Int32 name="i32_in" valueReference="13" causality="input" variability="discrete" start="0"/>
    <Int32 name="i32_out" valueReference="14" causality="output" variability="discrete"/>
    <UInt32 name="u32_in" valueReference="15" causality="input" variability="discrete" start="0"/>
    <UInt32 name="u32_out" valueReference="16" causality="output" variability="discrete"/>
    <Int64 name="i64_in" valueReference="17" causality="input" variability="discrete" start="0"/>
    <Int64 name="i64_out" valueReference="18" causality="output" variability="discrete"/>
    <UInt64 name="u64_in" valueReference="19" causality="input" variability="discrete" start="0"/>
    <UInt64 name="u64_out" valueReference="20" causality="output" variability="discrete"/>
    <Boolean name="bool_in" valueReference="21" causality="input" variability="discrete" start="false"/>
    <Boolean name="bool_out" valueReference="22" causality="output" variability="discrete"/>
    <Enumeration name="enum_in" valueReference="23" declaredType="Mode" causality="input" variability="discrete" start="1"/>
    <Enumeration name="enum_out" valueReference="24" declaredType="Mode" causality="output" variability="discrete"/>
    <String name="p_string" valueReference="25" causality="parameter" variability="fixed"><Start value="abc"/></String>
    <Int32 name="string_len" valueReference="26" causality="output" variability="discrete"/>
    <Binary name="p_binary" valueReference="27" causality="parameter" variability="fixed"><Start value="0a0b0c"/></Binary>
    <UInt64 name="binary_len" valueReference="28" causality="output" variability="discrete"/>
    <Int32 name="binary_sum" valueReference="29" causality="output" variability="discrete"/>
    <Float64 name="p_f64" valueReference="30" causality="parameter" variability="fixed" start="0.5" unit="mm"/>
    <Float64 name="echo_f64" valueReference="31" causality="output" variability="discrete" unit="mm"/>
    <Float64 name="fail_at" valueReference="32" causality="parameter" variability="fixed" start="-1"
        description="a step starting at or after this time fails (negative: never)"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="2"/><Output valueReference="4"/><Output valueReference="6"/>
    <Output valueReference="8"/><Output valueReference="10"/><Output valueReference="12"/>
    <Output valueReference="14"/><Output valueReference="16"/><Output valueReference="18"/>
    <Output valueReference="20"/><Output valueReference="22"/><Output valueReference="24"/>
    <Output valueReference="26"/><Output valueReference="28"/><Output valueReference="29"/>
    <Output valueReference="31"/>
    <InitialUnknown valueReference="2"/><InitialUnknown valueReference="4"/><InitialUnknown valueReference="6"/>
    <InitialUnknown valueReference="8"/><InitialUnknown valueReference="10"/><InitialUnknown valueReference="12"/>
    <InitialUnknown valueReference="14"/><InitialUnknown valueReference="16"/><InitialUnknown valueReference="18"/>
    <InitialUnknown valueReference="20"/><InitialUnknown valueReference="22"/><InitialUnknown valueReference="24"/>
    <InitialUnknown valueReference="26"/><InitialUnknown valueReference="28"/><InitialUnknown valueReference="29"/>
    <InitialUnknown valueReference="31"/>
  </ModelStructure>
</fmiModelDescription>
