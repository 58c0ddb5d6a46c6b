/*
 * float32 builds (birthsim_codegen.mcu FLOAT32, force-included before every source): the C
 * library's functions in their float forms.  The generated code calls sqrt, sin, cos, ... of
 * <math.h>, which are double: with casadi_real float each call would convert to double and run
 * the soft-double library on a single-precision FPU (Cortex-M4F).  <tgmath.h> would do this but
 * newlib's lacks the long double complex functions it names.  math.h is included first, so the
 * sources' own #include <math.h> changes nothing after these definitions.
 */
#ifndef BIRTHSIM_MCU_FLOAT32_H
#define BIRTHSIM_MCU_FLOAT32_H
#include <math.h>
#define sqrt(x) sqrtf(x)
#define sin(x) sinf(x)
#define cos(x) cosf(x)
#define tan(x) tanf(x)
#define asin(x) asinf(x)
#define acos(x) acosf(x)
#define atan(x) atanf(x)
#define atan2(y, x) atan2f(y, x)
#define sinh(x) sinhf(x)
#define cosh(x) coshf(x)
#define tanh(x) tanhf(x)
#define exp(x) expf(x)
#define expm1(x) expm1f(x)
#define log(x) logf(x)
#define log1p(x) log1pf(x)
#define pow(x, y) powf(x, y)
#define fabs(x) fabsf(x)
#define fmin(x, y) fminf(x, y)
#define fmax(x, y) fmaxf(x, y)
#define floor(x) floorf(x)
#define ceil(x) ceilf(x)
#define fmod(x, y) fmodf(x, y)
#endif
