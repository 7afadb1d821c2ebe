/* FMI 3.0 model exchange: the bouncing ball of me/bouncing_ball.h */
#define TOKEN "{pvi-cosim-test-bouncingball3-me-1}"
#include "../../me/bouncing_ball.h"
