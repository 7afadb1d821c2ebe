/* FMI 2.0 model exchange: the integrator with inputs of me/integrator.h */
#define GUID "{pvi-cosim-test-integrator2-me-1}"
#include "../../me/integrator.h"
