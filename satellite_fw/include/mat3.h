/*
 * 3x3 matrix helpers shared by the estimator and the FDI (header-only, no state).
 */
#ifndef TFR_MAT3_H
#define TFR_MAT3_H

/**
 * Si = S^-1 by the adjugate over the determinant (S symmetric positive definite: an innovation
 * covariance). Cofactor C_ij of S; (S^-1)_ji = C_ij / det S, det S = sum_j S_0j C_0j.
 */
static inline void mat3_inv(double S[3][3], double Si[3][3])
{
    double c00 = S[1][1] * S[2][2] - S[1][2] * S[2][1], c01 = S[1][2] * S[2][0] - S[1][0] * S[2][2];
    double c02 = S[1][0] * S[2][1] - S[1][1] * S[2][0];
    double det = S[0][0] * c00 + S[0][1] * c01 + S[0][2] * c02;
    Si[0][0] = c00 / det;
    Si[1][0] = c01 / det;
    Si[2][0] = c02 / det;
    Si[0][1] = (S[0][2] * S[2][1] - S[0][1] * S[2][2]) / det;
    Si[1][1] = (S[0][0] * S[2][2] - S[0][2] * S[2][0]) / det;
    Si[2][1] = (S[0][1] * S[2][0] - S[0][0] * S[2][1]) / det;
    Si[0][2] = (S[0][1] * S[1][2] - S[0][2] * S[1][1]) / det;
    Si[1][2] = (S[0][2] * S[1][0] - S[0][0] * S[1][2]) / det;
    Si[2][2] = (S[0][0] * S[1][1] - S[0][1] * S[1][0]) / det;
}

#endif
