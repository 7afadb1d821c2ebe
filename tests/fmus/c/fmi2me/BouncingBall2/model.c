/* FMI 2.0 model exchange: the bouncing ball of me/bouncing_ball.h */
#define GUID "{pvi-cosim-test-bouncingball2-me-1}"
#include "../../me/bouncing_ball.h"
