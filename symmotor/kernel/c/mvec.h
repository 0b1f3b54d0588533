/* symmotor: lets gcc call glibc's vector exp (libmvec) in loops over activation
   vectors; included when SYMMOTOR_MVEC is defined (gcc links -lmvec). */
#include <math.h>
extern double exp(double) __attribute__((simd("notinbranch")));
