// The generated kernel compiled as C++ with `double` a counting type: every +, -, *, / and fma
// the kernel's own code executes adds to a counter (the CasADi functions it calls are compiled
// as C and not counted). Built by tests/generated/test_kernel_fast.py with
//   -DKERNEL_C='"<prefix>_kernel.c"' -DPREFIX=<prefix>
// Usage: flop_counter inputs.bin   (the inputs file of vsgen bench's timing program)
// Prints "step <flops>" and "sim_step <flops>" (one controller_step, one RK4 sim_step).
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>

#define VSGEN_KERNEL_PLAIN 1   // the plain-C path of the kernel (no intrinsics on a counting type)

static long long flops = 0;

struct fdouble {
  double v;
  fdouble() = default;
  fdouble(double x) : v(x) {}
  fdouble& operator+=(fdouble o) { ++flops; v += o.v; return *this; }
  fdouble& operator-=(fdouble o) { ++flops; v -= o.v; return *this; }
  fdouble& operator*=(fdouble o) { ++flops; v *= o.v; return *this; }
  fdouble& operator/=(fdouble o) { ++flops; v /= o.v; return *this; }
};
static inline fdouble operator+(fdouble a, fdouble b) { ++flops; return a.v + b.v; }
static inline fdouble operator-(fdouble a, fdouble b) { ++flops; return a.v - b.v; }
static inline fdouble operator*(fdouble a, fdouble b) { ++flops; return a.v * b.v; }
static inline fdouble operator/(fdouble a, fdouble b) { ++flops; return a.v / b.v; }
static inline fdouble operator-(fdouble a) { return -a.v; }
static inline bool operator<(fdouble a, fdouble b) { return a.v < b.v; }
static inline bool operator>(fdouble a, fdouble b) { return a.v > b.v; }
static inline bool operator<=(fdouble a, fdouble b) { return a.v <= b.v; }
static inline bool operator>=(fdouble a, fdouble b) { return a.v >= b.v; }
static inline bool operator==(fdouble a, fdouble b) { return a.v == b.v; }
static inline bool operator!=(fdouble a, fdouble b) { return a.v != b.v; }
static inline fdouble fabs(fdouble a) { return std::fabs(a.v); }
static inline fdouble fma(fdouble a, fdouble b, fdouble c) { flops += 2; return std::fma(a.v, b.v, c.v); }

#define double fdouble
#define restrict __restrict__
#include KERNEL_C
#undef double
#undef restrict

#define CAT2(a, b) a##b
#define CAT(a, b) CAT2(a, b)
#define FN(name) CAT(PREFIX, name)

int main(int argc, char** argv) {
  const size_t n_in = 9 + 3 + 36 + NR + NR + P + (size_t)P * P + 3 + NX + PAR_SIZE;
  static_assert(sizeof(fdouble) == sizeof(double), "fdouble is a double");
  fdouble* buf = static_cast<fdouble*>(calloc(n_in, sizeof(fdouble)));
  fdouble* work = static_cast<fdouble*>(calloc(W_SIZE, sizeof(fdouble)));
  long long* iwork = static_cast<long long*>(calloc(FN(_iwork_size)(), sizeof(long long)));
  fdouble* Gd = static_cast<fdouble*>(calloc((size_t)P * P, sizeof(fdouble)));
  fdouble* xn = static_cast<fdouble*>(calloc(NX, sizeof(fdouble)));
  fdouble u[NJ], ph[NR], zh[NPTS], td[P], info[INFO_SIZE];
  FILE* f = argc == 2 ? fopen(argv[1], "rb") : nullptr;
  if (!buf || !work || !iwork || !Gd || !xn || !f || fread(buf, sizeof(fdouble), n_in, f) != n_in) {
    fprintf(stderr, "usage: %s inputs.bin (%zu doubles)\n", argv[0], n_in);
    return 2;
  }
  fclose(f);
  fdouble *R = buf, *xr = R + 9, *J = xr + 3, *p = J + 36, *pd = p + NR, *th = pd + NR;
  fdouble *G = th + P, *x = G + (size_t)P * P + 3, *par = x + NX;
  fdouble k = G[(size_t)P * P], alpha = G[(size_t)P * P + 1], umax = G[(size_t)P * P + 2];
  flops = 0;
  if (FN(_controller_step)(R, xr, J, p, pd, th, G, k, alpha, umax, u, ph, zh, td, Gd, work, iwork))
    return 3;
  printf("step %lld\n", flops);
  flops = 0;
  if (FN(_sim_step)(x, par, 1e-3, 0, xn, info, work, iwork)) return 4;
  printf("sim_step %lld\n", flops);
  printf("projections %g\n", info[INFO_PROJECTIONS].v);
  return 0;
}
