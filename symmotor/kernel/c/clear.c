void casadi_clear(casadi_real* x, casadi_int n) {
  /* symmotor: memset, same values. */
  if (x && n > 0) memset(x, 0, (size_t) n * sizeof(casadi_real));
}
