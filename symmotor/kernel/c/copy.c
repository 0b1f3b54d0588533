void casadi_copy(const casadi_real* x, casadi_int n, casadi_real* y) {
  /* symmotor: memmove/memset, same values. */
  if (y && n > 0) {
    if (x) {
      if (x != y) memmove(y, x, (size_t) n * sizeof(casadi_real));
    } else {
      memset(y, 0, (size_t) n * sizeof(casadi_real));
    }
  }
}
