/* exo_dual: chain.h's external names with the arm's letter DUAL_SIDE appended (Chain ->
 * ChainL, chain_kinematics -> chain_kinematicsL, ...), so that the generic chain is
 * compiled at two sizes into one binary: chain_left.c and chain_right.c define the
 * functions, dual.h declares both. Deliberately no include guard. */
#ifndef CHAIN_CAT
#define CHAIN_CAT2(a, b) a##b
#define CHAIN_CAT(a, b) CHAIN_CAT2(a, b)
#endif
#define Chain CHAIN_CAT(Chain, DUAL_SIDE)
#define ChainKin CHAIN_CAT(ChainKin, DUAL_SIDE)
#define chain_setup CHAIN_CAT(chain_setup, DUAL_SIDE)
#define chain_kinematics CHAIN_CAT(chain_kinematics, DUAL_SIDE)
#define chain_jdot_qdot CHAIN_CAT(chain_jdot_qdot, DUAL_SIDE)
#define chain_forward_dynamics CHAIN_CAT(chain_forward_dynamics, DUAL_SIDE)
#define chain_aba CHAIN_CAT(chain_aba, DUAL_SIDE)
#define chain_rnea CHAIN_CAT(chain_rnea, DUAL_SIDE)
#define chain_crba CHAIN_CAT(chain_crba, DUAL_SIDE)
