void casadi_kron_dense(const casadi_real* a, casadi_int mA, casadi_int nA,
                       const casadi_real* b, casadi_int mB, casadi_int nB,
                       casadi_real* r) {
  /* symmotor: CasADi's products in CasADi's order; vectors with 2-4 rows unrolled. */
  casadi_int j, s, i, rr, k;
  casadi_real a_val, b0, b1, b2, b3;
  if (nA == 1 && nB == 1 && mB >= 2 && mB <= 4) {
    b0 = b[0]; b1 = b[1]; b2 = mB > 2 ? b[2] : 0; b3 = mB > 3 ? b[3] : 0;
    if (mB == 2) {
      for (i=0; i<mA; ++i) { a_val = a[i]; r[0] = a_val * b0; r[1] = a_val * b1; r += 2; }
    } else if (mB == 3) {
      for (i=0; i<mA; ++i) {
        a_val = a[i]; r[0] = a_val * b0; r[1] = a_val * b1; r[2] = a_val * b2; r += 3;
      }
    } else {
      for (i=0; i<mA; ++i) {
        a_val = a[i]; r[0] = a_val * b0; r[1] = a_val * b1; r[2] = a_val * b2;
        r[3] = a_val * b3; r += 4;
      }
    }
    return;
  }
#include "kron_dense_matrix.inc"
}
