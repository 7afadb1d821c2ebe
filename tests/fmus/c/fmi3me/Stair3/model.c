/* FMI 3.0 model exchange: the time-event counter of me/stair.h */
#define TOKEN "{pvi-cosim-test-stair3-me-1}"
#include "../../me/stair.h"
