/* Entry points our test FMUs do not support (FMU state, derivatives, model exchange, clocks; with
 * ME_FRAME, for the FMI 3.0 model-exchange frame: co-simulation and the types it lacks).
 * fmpy resolves every function of the standard by name when it loads an FMU, so each must exist.
 * This file deliberately includes no FMI header: the definitions take no declared parameters and
 * return the error status (3 in FMI 2.0 and 3.0), which is safe under the C calling convention. */
#ifdef _WIN32
#define STUB(name) __declspec(dllexport) int name(void) { return 3; }
#else
#define STUB(name) int name(void) { return 3; }
#endif
#ifdef FMI3
#ifdef ME_FRAME
/* the model-exchange frame (fmi3me/) has no co-simulation and only Float64, Int32, Boolean variables */
STUB(fmi3InstantiateCoSimulation)
STUB(fmi3DoStep)
STUB(fmi3EnterStepMode)
STUB(fmi3GetFloat32)
STUB(fmi3SetFloat32)
STUB(fmi3GetInt8)
STUB(fmi3SetInt8)
STUB(fmi3GetUInt8)
STUB(fmi3SetUInt8)
STUB(fmi3GetInt16)
STUB(fmi3SetInt16)
STUB(fmi3GetUInt16)
STUB(fmi3SetUInt16)
STUB(fmi3GetUInt32)
STUB(fmi3SetUInt32)
STUB(fmi3GetInt64)
STUB(fmi3SetInt64)
STUB(fmi3GetUInt64)
STUB(fmi3SetUInt64)
STUB(fmi3GetString)
STUB(fmi3SetString)
STUB(fmi3GetBinary)
STUB(fmi3SetBinary)
#endif
#ifndef ME_FRAME
STUB(fmi3InstantiateModelExchange)
#endif
STUB(fmi3InstantiateScheduledExecution)
#ifndef ME_FRAME
STUB(fmi3EnterEventMode)
#endif
STUB(fmi3GetClock)
STUB(fmi3SetClock)
STUB(fmi3GetNumberOfVariableDependencies)
STUB(fmi3GetVariableDependencies)
STUB(fmi3GetFMUState)
STUB(fmi3SetFMUState)
STUB(fmi3FreeFMUState)
STUB(fmi3SerializedFMUStateSize)
STUB(fmi3SerializeFMUState)
STUB(fmi3DeserializeFMUState)
STUB(fmi3GetDirectionalDerivative)
STUB(fmi3GetAdjointDerivative)
STUB(fmi3EnterConfigurationMode)
STUB(fmi3ExitConfigurationMode)
STUB(fmi3GetIntervalDecimal)
STUB(fmi3GetIntervalFraction)
STUB(fmi3GetShiftDecimal)
STUB(fmi3GetShiftFraction)
STUB(fmi3SetIntervalDecimal)
STUB(fmi3SetIntervalFraction)
STUB(fmi3SetShiftDecimal)
STUB(fmi3SetShiftFraction)
STUB(fmi3EvaluateDiscreteStates)
#ifndef ME_FRAME
STUB(fmi3UpdateDiscreteStates)
#endif
#ifndef ME_FRAME
STUB(fmi3EnterContinuousTimeMode)
#endif
#ifndef ME_FRAME
STUB(fmi3CompletedIntegratorStep)
#endif
#ifndef ME_FRAME
STUB(fmi3SetTime)
#endif
#ifndef ME_FRAME
STUB(fmi3SetContinuousStates)
#endif
#ifndef ME_FRAME
STUB(fmi3GetContinuousStateDerivatives)
#endif
#ifndef ME_FRAME
STUB(fmi3GetEventIndicators)
#endif
#ifndef ME_FRAME
STUB(fmi3GetContinuousStates)
#endif
#ifndef ME_FRAME
STUB(fmi3GetNominalsOfContinuousStates)
#endif
#ifndef ME_FRAME
STUB(fmi3GetNumberOfEventIndicators)
#endif
#ifndef ME_FRAME
STUB(fmi3GetNumberOfContinuousStates)
#endif
STUB(fmi3GetOutputDerivatives)
STUB(fmi3ActivateModelPartition)
#else
STUB(fmi2GetFMUstate)
STUB(fmi2SetFMUstate)
STUB(fmi2FreeFMUstate)
STUB(fmi2SerializedFMUstateSize)
STUB(fmi2SerializeFMUstate)
STUB(fmi2DeSerializeFMUstate)
STUB(fmi2GetDirectionalDerivative)
STUB(fmi2SetRealInputDerivatives)
STUB(fmi2GetRealOutputDerivatives)
STUB(fmi2EnterEventMode)
STUB(fmi2NewDiscreteStates)
STUB(fmi2EnterContinuousTimeMode)
STUB(fmi2CompletedIntegratorStep)
STUB(fmi2SetTime)
STUB(fmi2SetContinuousStates)
STUB(fmi2GetDerivatives)
STUB(fmi2GetEventIndicators)
STUB(fmi2GetContinuousStates)
STUB(fmi2GetNominalsOfContinuousStates)
#endif
