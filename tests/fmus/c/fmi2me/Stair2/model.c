/* FMI 2.0 model exchange: the time-event counter of me/stair.h */
#define GUID "{pvi-cosim-test-stair2-me-1}"
#include "../../me/stair.h"
