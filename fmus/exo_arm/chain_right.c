/* exo_dual: the generic chain (chain.c) at the right arm's size, DIM_nB joints, with its
 * names suffixed R (chain_names.h). Empty in the other variants. */
#include "model_vars.h"
#ifdef DIM_arms
#undef DIM_n
#define DIM_n DIM_nB
#define DUAL_SIDE R
#include "chain_names.h"
#include "chain.c"
#endif
