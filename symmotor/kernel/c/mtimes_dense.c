void casadi_mtimes_dense(const casadi_real* x, casadi_int nrow_x, casadi_int ncol_x,
    const casadi_real* y, casadi_int ncol_y, casadi_real* z, casadi_int tr) {
  /* symmotor: CasADi's loop order and summation order, accumulators in registers. */
  casadi_int i, j, k;
  casadi_real a0, a1;
  const casadi_real* yy;
  if (tr) {
    for (i=0; i<ncol_y; ++i) {
      for (j=0; j<ncol_x; ++j) {
        a0 = z[j + i*ncol_x];
        for (k=0; k<nrow_x; ++k) a0 += x[k + j*nrow_x] * y[k + i*nrow_x];
        z[j + i*ncol_x] = a0;
      }
    }
  } else if (nrow_x == 2) {
    for (i=0; i<ncol_y; ++i) {
      a0 = z[i*2];
      a1 = z[1 + i*2];
      yy = y + i*ncol_x;
      for (k=0; k<ncol_x; ++k) {
        a0 += x[2*k] * yy[k];
        a1 += x[1 + 2*k] * yy[k];
      }
      z[i*2] = a0;
      z[1 + i*2] = a1;
    }
  } else {
    for (i=0; i<ncol_y; ++i) {
      for (j=0; j<nrow_x; ++j) {
        a0 = z[j + i*nrow_x];
        for (k=0; k<ncol_x; ++k) a0 += x[j + k*nrow_x] * y[k + i*ncol_x];
        z[j + i*nrow_x] = a0;
      }
    }
  }
}
