/* exo_dual: the generic chain (chain.c) at the left arm's size, DIM_nA joints, with its
 * names suffixed L (chain_names.h). Empty in the other variants. */
#include "model_vars.h"
#ifdef DIM_arms
#undef DIM_n
#define DIM_n DIM_nA
#define DUAL_SIDE L
#include "chain_names.h"
#include "chain.c"
#endif
