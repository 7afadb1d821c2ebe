/* FMI 3.0 model exchange: Dahlquist's test equation of me/dahlquist.h */
#define TOKEN "{pvi-cosim-test-dahlquist3-me-1}"
#include "../../me/dahlquist.h"
