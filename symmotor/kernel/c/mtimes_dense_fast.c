void casadi_mtimes_dense(const casadi_real* x, casadi_int nrow_x, casadi_int ncol_x,
    const casadi_real* y, casadi_int ncol_y, casadi_real* z, casadi_int tr) {
  /* symmotor fast: the same products, sums reassociated over several vector
     accumulators (not bit-identical to CasADi's order). */
  const casadi_int L = SYMMOTOR_LANES;
  casadi_int i, j, k, l;
  casadi_real a0, a1;
  const casadi_real *yy, *xx;
  if (tr) {
    for (i=0; i<ncol_y; ++i) {
      yy = y + i*nrow_x;
      for (j=0; j<ncol_x; ++j) {
        symmotor_vd s0 = {0}, s1 = {0}, u, v;
        xx = x + j*nrow_x;
        for (k=0; k+2*L<=nrow_x; k+=2*L) {
          SYMMOTOR_LD(u, xx + k); SYMMOTOR_LD(v, yy + k); s0 += u * v;
          SYMMOTOR_LD(u, xx + k + L); SYMMOTOR_LD(v, yy + k + L); s1 += u * v;
        }
        s0 += s1;
        a0 = z[j + i*ncol_x];
        for (; k<nrow_x; ++k) a0 += xx[k] * yy[k];
        for (l=0; l<L; ++l) a0 += s0[l];
        z[j + i*ncol_x] = a0;
      }
    }
  } else if (nrow_x == 2 && ncol_x < 2*L) {  /* short rows: scalar sums */
    for (i=0; i<ncol_y; ++i) {
      yy = y + i*ncol_x;
      a0 = z[i*2];
      a1 = z[1 + i*2];
      for (k=0; k<ncol_x; ++k) {
        a0 += x[2*k] * yy[k];
        a1 += x[1 + 2*k] * yy[k];
      }
      z[i*2] = a0;
      z[1 + i*2] = a1;
    }
  } else if (nrow_x == 2) {
    const symmotor_vi lo = SYMMOTOR_LO, hi = SYMMOTOR_HI;
    for (i=0; i<ncol_y; ++i) {
      /* lanes alternate rows 0 and 1 of consecutive columns: x[2k..] times (y_k, y_k,
         y_k+1, y_k+1, ...); eight independent accumulators over 4 L columns */
      symmotor_vd s0 = {0}, s1 = {0}, s2 = {0}, s3 = {0}, s4 = {0}, s5 = {0}, s6 = {0},
                  s7 = {0}, ya, yb, u;
      yy = y + i*ncol_x;
      for (k=0; k+4*L<=ncol_x; k+=4*L) {
        xx = x + 2*k;
        SYMMOTOR_LD(ya, yy + k); SYMMOTOR_LD(yb, yy + k + L);
        SYMMOTOR_LD(u, xx); s0 += u * __builtin_shuffle(ya, lo);
        SYMMOTOR_LD(u, xx + L); s1 += u * __builtin_shuffle(ya, hi);
        SYMMOTOR_LD(u, xx + 2*L); s2 += u * __builtin_shuffle(yb, lo);
        SYMMOTOR_LD(u, xx + 3*L); s3 += u * __builtin_shuffle(yb, hi);
        SYMMOTOR_LD(ya, yy + k + 2*L); SYMMOTOR_LD(yb, yy + k + 3*L);
        SYMMOTOR_LD(u, xx + 4*L); s4 += u * __builtin_shuffle(ya, lo);
        SYMMOTOR_LD(u, xx + 5*L); s5 += u * __builtin_shuffle(ya, hi);
        SYMMOTOR_LD(u, xx + 6*L); s6 += u * __builtin_shuffle(yb, lo);
        SYMMOTOR_LD(u, xx + 7*L); s7 += u * __builtin_shuffle(yb, hi);
      }
      for (; k+L<=ncol_x; k+=L) {  /* L columns at a time */
        xx = x + 2*k;
        SYMMOTOR_LD(ya, yy + k);
        SYMMOTOR_LD(u, xx); s0 += u * __builtin_shuffle(ya, lo);
        SYMMOTOR_LD(u, xx + L); s1 += u * __builtin_shuffle(ya, hi);
      }
      s0 = ((s0 + s1) + (s2 + s3)) + ((s4 + s5) + (s6 + s7));
      a0 = z[i*2];
      a1 = z[1 + i*2];
      for (; k<ncol_x; ++k) {
        a0 += x[2*k] * yy[k];
        a1 += x[1 + 2*k] * yy[k];
      }
      for (l=0; l<L; l+=2) {
        a0 += s0[l];
        a1 += s0[l + 1];
      }
      z[i*2] = a0;
      z[1 + i*2] = a1;
    }
  } else {
    for (i=0; i<ncol_y; ++i) {  /* column by column: z += x[:, k] y_k, vectorises over j */
      yy = y + i*ncol_x;
      for (k=0; k<ncol_x; ++k) {
        a0 = yy[k];
        xx = x + k*nrow_x;
        for (j=0; j<nrow_x; ++j) z[j + i*nrow_x] += xx[j] * a0;
      }
    }
  }
}
