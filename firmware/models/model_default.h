/* The network the firmware runs (docs/fixedpoint.md descriptor). */
#ifndef MODEL_DEFAULT_H
#define MODEL_DEFAULT_H

#include "ss_mlp.h"

extern const ss_model_t ss_model_default;

#endif /* MODEL_DEFAULT_H */
