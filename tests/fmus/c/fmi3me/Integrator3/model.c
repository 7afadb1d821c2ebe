/* FMI 3.0 model exchange: the integrator with inputs of me/integrator.h */
#define TOKEN "{pvi-cosim-test-integrator3-me-1}"
#include "../../me/integrator.h"
