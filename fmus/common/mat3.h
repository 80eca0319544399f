/* 3-vectors and row-major 3x3 matrices, for the arms' kinematics and dynamics (chain.c,
 * dual_arms.c, dual.c) and paper B's relative kinematics (relkin.c). Each result is
 * computed into temporaries first, so that out may alias an argument. */
#ifndef MAT3_H
#define MAT3_H

#include <math.h>
#include <string.h>

static inline void cross(const double a[3], const double b[3], double out[3])
{
    double x = a[1] * b[2] - a[2] * b[1];
    double y = a[2] * b[0] - a[0] * b[2];
    double z = a[0] * b[1] - a[1] * b[0];
    out[0] = x;
    out[1] = y;
    out[2] = z;
}

static inline void mat_vec(const double m[9], const double v[3], double out[3])
{
    double x = m[0] * v[0] + m[1] * v[1] + m[2] * v[2];
    double y = m[3] * v[0] + m[4] * v[1] + m[5] * v[2];
    double z = m[6] * v[0] + m[7] * v[1] + m[8] * v[2];
    out[0] = x;
    out[1] = y;
    out[2] = z;
}

static inline void mat_t_vec(const double m[9], const double v[3], double out[3]) /* m^T v */
{
    double x = m[0] * v[0] + m[3] * v[1] + m[6] * v[2];
    double y = m[1] * v[0] + m[4] * v[1] + m[7] * v[2];
    double z = m[2] * v[0] + m[5] * v[1] + m[8] * v[2];
    out[0] = x;
    out[1] = y;
    out[2] = z;
}

static inline void mat_mul(const double a[9], const double b[9], double out[9])
{
    double t[9];
    int r, k;
    for (r = 0; r < 3; r++)
        for (k = 0; k < 3; k++)
            t[r * 3 + k] = a[r * 3] * b[k] + a[r * 3 + 1] * b[3 + k] + a[r * 3 + 2] * b[6 + k];
    memcpy(out, t, sizeof t);
}

static inline void mat_t_mul(const double a[9], const double b[9], double out[9]) /* a^T b */
{
    double t[9];
    int r, k;
    for (r = 0; r < 3; r++)
        for (k = 0; k < 3; k++)
            t[r * 3 + k] = a[r] * b[k] + a[3 + r] * b[3 + k] + a[6 + r] * b[6 + k];
    memcpy(out, t, sizeof t);
}

static inline void transpose(const double a[9], double out[9])
{
    double t[9];
    int r, k;
    for (r = 0; r < 3; r++)
        for (k = 0; k < 3; k++) t[k * 3 + r] = a[r * 3 + k];
    memcpy(out, t, sizeof t);
}

/* [v]x: skew(v) w = v x w */
static inline void skew(const double v[3], double out[9])
{
    out[0] = 0.0;   out[1] = -v[2]; out[2] = v[1];
    out[3] = v[2];  out[4] = 0.0;   out[5] = -v[0];
    out[6] = -v[1]; out[7] = v[0];  out[8] = 0.0;
}

/* URDF: R = Rz(yaw) Ry(pitch) Rx(roll) */
static inline void rpy_matrix(const double rpy[3], double R[9])
{
    double cr = cos(rpy[0]), sr = sin(rpy[0]), cp = cos(rpy[1]), sp = sin(rpy[1]);
    double cy = cos(rpy[2]), sy = sin(rpy[2]);
    R[0] = cy * cp; R[1] = cy * sp * sr - sy * cr; R[2] = cy * sp * cr + sy * sr;
    R[3] = sy * cp; R[4] = sy * sp * sr + cy * cr; R[5] = sy * sp * cr - cy * sr;
    R[6] = -sp;     R[7] = cp * sr;                R[8] = cp * cr;
}

#endif
