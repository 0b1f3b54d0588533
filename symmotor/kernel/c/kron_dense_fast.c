void casadi_kron_dense(const casadi_real* a, casadi_int mA, casadi_int nA,
                       const casadi_real* b, casadi_int mB, casadi_int nB,
                       casadi_real* r) {
  /* symmotor fast: CasADi's products (a Kronecker product has no sums, so the values
     are CasADi's), written as 4-double vector stores when both factors are vectors. */
  typedef double v4 __attribute__((vector_size(32)));
  typedef long long i4 __attribute__((vector_size(32)));
  casadi_int j, s, i, rr, k;
  casadi_real a_val;
  v4 av, bv;
  if (nA == 1 && nB == 1 && mB == 4) {
    SYMMOTOR_LD(bv, b);
    for (i=0; i<mA; ++i) { av = a[i] * bv; memcpy(r + 4*i, &av, sizeof(av)); }
    return;
  }
  if (nA == 1 && nB == 1 && mB == 3) {  /* four rows of a: three vectors */
    const v4 b0 = {b[0], b[1], b[2], b[0]}, b1 = {b[1], b[2], b[0], b[1]},
             b2 = {b[2], b[0], b[1], b[2]};
    const i4 p0 = {0, 0, 0, 1}, p1 = {1, 1, 2, 2}, p2 = {2, 3, 3, 3};
    for (i=0; i+4<=mA; i+=4) {
      SYMMOTOR_LD(av, a + i);
      bv = __builtin_shuffle(av, p0) * b0; memcpy(r + 3*i, &bv, sizeof(bv));
      bv = __builtin_shuffle(av, p1) * b1; memcpy(r + 3*i + 4, &bv, sizeof(bv));
      bv = __builtin_shuffle(av, p2) * b2; memcpy(r + 3*i + 8, &bv, sizeof(bv));
    }
    for (; i<mA; ++i) { r[3*i] = a[i] * b[0]; r[3*i+1] = a[i] * b[1]; r[3*i+2] = a[i] * b[2]; }
    return;
  }
  if (nA == 1 && nB == 1 && mB == 2) {  /* four rows of a: two vectors */
    const v4 b01 = {b[0], b[1], b[0], b[1]};
    const i4 p0 = {0, 0, 1, 1}, p1 = {2, 2, 3, 3};
    for (i=0; i+4<=mA; i+=4) {
      SYMMOTOR_LD(av, a + i);
      bv = __builtin_shuffle(av, p0) * b01; memcpy(r + 2*i, &bv, sizeof(bv));
      bv = __builtin_shuffle(av, p1) * b01; memcpy(r + 2*i + 4, &bv, sizeof(bv));
    }
    for (; i<mA; ++i) { r[2*i] = a[i] * b[0]; r[2*i+1] = a[i] * b[1]; }
    return;
  }
  if (nA == 1 && nB == 1) {  /* rows of mB: vectors of four, then the rest */
    for (i=0; i<mA; ++i) {
      a_val = a[i];
      for (rr=0; rr+4<=mB; rr+=4) {
        SYMMOTOR_LD(bv, b + rr); av = a_val * bv; memcpy(r + rr, &av, sizeof(av));
      }
      for (; rr<mB; ++rr) r[rr] = a_val * b[rr];
      r += mB;
    }
    return;
  }
#include "kron_dense_matrix.inc"
}
