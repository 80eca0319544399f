/* The FMI glue of fmus/common, compiled for the scenario FMU: the entry points that
 * also manage the inner FMUs (system_fmu.c) take the glue's under another name. */
#include "fmi2Functions.h"

#undef fmi2Instantiate
#undef fmi2FreeInstance
#undef fmi2SetupExperiment
#undef fmi2EnterInitializationMode
#undef fmi2ExitInitializationMode
#undef fmi2Terminate
#undef fmi2Reset
#undef fmi2GetFMUstate
#undef fmi2SetFMUstate
#undef fmi2FreeFMUstate
#undef fmi2SerializedFMUstateSize
#undef fmi2SerializeFMUstate
#undef fmi2DeSerializeFMUstate
#define fmi2Instantiate glue_fmi2Instantiate
#define fmi2FreeInstance glue_fmi2FreeInstance
#define fmi2SetupExperiment glue_fmi2SetupExperiment
#define fmi2EnterInitializationMode glue_fmi2EnterInitializationMode
#define fmi2ExitInitializationMode glue_fmi2ExitInitializationMode
#define fmi2Terminate glue_fmi2Terminate
#define fmi2Reset glue_fmi2Reset
#define fmi2GetFMUstate glue_fmi2GetFMUstate
#define fmi2SetFMUstate glue_fmi2SetFMUstate
#define fmi2FreeFMUstate glue_fmi2FreeFMUstate
#define fmi2SerializedFMUstateSize glue_fmi2SerializedFMUstateSize
#define fmi2SerializeFMUstate glue_fmi2SerializeFMUstate
#define fmi2DeSerializeFMUstate glue_fmi2DeSerializeFMUstate

#include "fmu_glue.c"
