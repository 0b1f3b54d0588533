  /* symmotor: CasADi's loop for matrices, in its order */
  k = 0;
  for (j=0; j<nA; ++j) {
    for (s=0; s<nB; ++s) {
      for (i=0; i<mA; ++i) {
        a_val = a[j*mA + i];
        for (rr=0; rr<mB; ++rr) {
          r[k++] = a_val * b[s*mB + rr];
        }
      }
    }
  }
