/* FMI 2.0 model exchange: Dahlquist's test equation of me/dahlquist.h */
#define GUID "{pvi-cosim-test-dahlquist2-me-1}"
#include "../../me/dahlquist.h"
