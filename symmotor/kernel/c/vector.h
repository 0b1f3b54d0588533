/* symmotor fast kernel: vector types (symmotor_vd: SYMMOTOR_LANES doubles, 8 with
   AVX-512, else 4) and an unaligned load SYMMOTOR_LD. */
#define SYMMOTOR_LD(v, p) memcpy(&(v), (p), sizeof(v))
#ifdef SYMMOTOR_MVEC
#include "mvec.h"
#endif
#if defined(__AVX512F__)
#define SYMMOTOR_LANES 8
typedef double symmotor_vd __attribute__((vector_size(64)));
typedef long long symmotor_vi __attribute__((vector_size(64)));
#define SYMMOTOR_LO {0, 0, 1, 1, 2, 2, 3, 3}
#define SYMMOTOR_HI {4, 4, 5, 5, 6, 6, 7, 7}
#else
#define SYMMOTOR_LANES 4
typedef double symmotor_vd __attribute__((vector_size(32)));
typedef long long symmotor_vi __attribute__((vector_size(32)));
#define SYMMOTOR_LO {0, 0, 1, 1}
#define SYMMOTOR_HI {2, 2, 3, 3}
#endif
