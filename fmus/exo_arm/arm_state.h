/* The continuous state's layout, one arm or two (DIM_n joints, DIM_m hand coordinates):
 * q, qd, the hands' positions and velocities, the lagged cuff-sensor forces. */
#ifndef ARM_STATE_H
#define ARM_STATE_H

#define IX_Q 0
#define IX_QD DIM_n
#define IX_XH (2 * DIM_n)
#define IX_XDH (2 * DIM_n + DIM_m)
#define IX_FLAG (2 * DIM_n + 2 * DIM_m)
#define NX (2 * DIM_n + 3 * DIM_m)

#endif
