/* symmotor fast kernel: the driver's loops over a 2-row weight W (n columns). Each
   is one function called for every weight, never a copy inlined per weight: with
   -fassociative-math two copies of one loop may be compiled with different sums, and
   identical modules must stay identical. Needs vector.h. */
static __attribute__((noinline)) void symmotor_rank1_2(
    casadi_real* __restrict W, const casadi_real* __restrict g, casadi_int n,
    casadi_real rc0, casadi_real rc1) {
  /* W += (rc0, rc1)^T g^T, two rows per vector lane pair */
  const symmotor_vi lo = SYMMOTOR_LO, hi = SYMMOTOR_HI;
  symmotor_vd rc, gv, u;
  casadi_int i;
  for (i = 0; i < SYMMOTOR_LANES; ++i) rc[i] = i % 2 ? rc1 : rc0;
  for (i = 0; i + SYMMOTOR_LANES <= n; i += SYMMOTOR_LANES) {
    SYMMOTOR_LD(gv, g + i);
    SYMMOTOR_LD(u, W + 2 * i);
    u += rc * __builtin_shuffle(gv, lo);
    memcpy(W + 2 * i, &u, sizeof(u));
    SYMMOTOR_LD(u, W + 2 * i + SYMMOTOR_LANES);
    u += rc * __builtin_shuffle(gv, hi);
    memcpy(W + 2 * i + SYMMOTOR_LANES, &u, sizeof(u));
  }
  for (; i < n; ++i) {
    W[2 * i] += rc0 * g[i];
    W[1 + 2 * i] += rc1 * g[i];
  }
}

static __attribute__((noinline)) void symmotor_fused_2(
    casadi_real* __restrict W, const casadi_real* __restrict gp,
    const casadi_real* __restrict gc, casadi_int n, int pend, casadi_real rc0,
    casadi_real rc1, casadi_real* __restrict y) {
  /* y = W gc after W += (rc0, rc1)^T gp^T when pend: one pass over W, four accumulators */
  const symmotor_vi lo = SYMMOTOR_LO, hi = SYMMOTOR_HI;
  const casadi_int L = SYMMOTOR_LANES;
  symmotor_vd s0 = {0}, s1 = {0}, s2 = {0}, s3 = {0}, rc, u, ga, gb;
  casadi_real y0 = 0, y1 = 0;
  casadi_int i;
  for (i = 0; i < L; ++i) rc[i] = i % 2 ? rc1 : rc0;
  if (pend) {
    for (i = 0; i + 2 * L <= n; i += 2 * L) {
      SYMMOTOR_LD(ga, gp + i); SYMMOTOR_LD(gb, gc + i);
      SYMMOTOR_LD(u, W + 2 * i); u += rc * __builtin_shuffle(ga, lo);
      memcpy(W + 2 * i, &u, sizeof(u)); s0 += u * __builtin_shuffle(gb, lo);
      SYMMOTOR_LD(u, W + 2 * i + L); u += rc * __builtin_shuffle(ga, hi);
      memcpy(W + 2 * i + L, &u, sizeof(u)); s1 += u * __builtin_shuffle(gb, hi);
      SYMMOTOR_LD(ga, gp + i + L); SYMMOTOR_LD(gb, gc + i + L);
      SYMMOTOR_LD(u, W + 2 * i + 2 * L); u += rc * __builtin_shuffle(ga, lo);
      memcpy(W + 2 * i + 2 * L, &u, sizeof(u)); s2 += u * __builtin_shuffle(gb, lo);
      SYMMOTOR_LD(u, W + 2 * i + 3 * L); u += rc * __builtin_shuffle(ga, hi);
      memcpy(W + 2 * i + 3 * L, &u, sizeof(u)); s3 += u * __builtin_shuffle(gb, hi);
    }
    for (; i < n; ++i) {
      W[2 * i] += rc0 * gp[i];
      W[1 + 2 * i] += rc1 * gp[i];
      y0 += W[2 * i] * gc[i];
      y1 += W[1 + 2 * i] * gc[i];
    }
  } else {
    for (i = 0; i + 2 * L <= n; i += 2 * L) {
      SYMMOTOR_LD(gb, gc + i);
      SYMMOTOR_LD(u, W + 2 * i); s0 += u * __builtin_shuffle(gb, lo);
      SYMMOTOR_LD(u, W + 2 * i + L); s1 += u * __builtin_shuffle(gb, hi);
      SYMMOTOR_LD(gb, gc + i + L);
      SYMMOTOR_LD(u, W + 2 * i + 2 * L); s2 += u * __builtin_shuffle(gb, lo);
      SYMMOTOR_LD(u, W + 2 * i + 3 * L); s3 += u * __builtin_shuffle(gb, hi);
    }
    for (; i < n; ++i) {
      y0 += W[2 * i] * gc[i];
      y1 += W[1 + 2 * i] * gc[i];
    }
  }
  s0 = (s0 + s1) + (s2 + s3);
  for (i = 0; i < L; i += 2) { y0 += s0[i]; y1 += s0[i + 1]; }
  y[0] = y0;
  y[1] = y1;
}
