/* Test harness for the generated estimator kernel (tests/generated/test_c_code.py).
 *
 * Built with -DVSGEN_PREFIX=vsgen_<configuration> -DVSGEN_KERNEL_H="\"vsgen_<cfg>_kernel.h\""
 * together with the generated sources, plain C99, under AddressSanitizer/UBSan or valgrind.
 * Every buffer is allocated here, exactly as large as the kernel says (work_size, iwork_size,
 * the sizes in the header), and filled with NaN / garbage first, so that a read past a buffer
 * or of an unwritten work entry shows up as a sanitizer report or as NaN in the output.
 *
 * usage: harness INPUT_FILE
 * INPUT_FILE holds whitespace-separated numbers:
 *   P NR N NX NPARAMS NINFO                         (checked against the header)
 *   R_r(9) x_r(3) J_r(36) p(NR) p_d(NR) theta_hat(P) Gamma(P*P) k alpha u_max
 *   x(NX) params(NPARAMS) dt n_rk4 n_euler
 * All matrices column-major. Prints "name count v1 v2 ..." lines with %.17g:
 *   sizes, ret, u, p_hat, z_hat, theta_dot, Gamma_dot (controller_step), then after n_rk4 RK4
 *   steps x_rk4 and info_rk4 (of the last step), then after n_euler Euler steps from the same x,
 *   x_euler and info_euler.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include VSGEN_KERNEL_H

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)
#define K(name) CAT(VSGEN_PREFIX, name)

#define HP K(_P)
#define HNR K(_NR)
#define HN K(_N)
#define HNX K(_N_STATE)
#define HNPAR K(_N_PARAMS)
#define HNINFO K(_N_INFO)

static void fail(const char* what) {
  fprintf(stderr, "harness: %s\n", what);
  exit(2);
}

static double* vec(long n) {
  long i;
  double* a = (double*)malloc(sizeof(double) * (size_t)(n > 0 ? n : 1));
  if (!a) fail("out of memory");
  for (i = 0; i < n; ++i) a[i] = nan("");
  return a;
}

static void read_into(FILE* f, double* a, long n, const char* what) {
  long i;
  for (i = 0; i < n; ++i)
    if (fscanf(f, "%lf", &a[i]) != 1) {
      fprintf(stderr, "harness: cannot read %s[%ld]\n", what, i);
      exit(2);
    }
}

static void print(const char* name, const double* a, long n) {
  long i;
  printf("%s %ld", name, n);
  for (i = 0; i < n; ++i) printf(" %.17g", a[i]);
  printf("\n");
}

int main(int argc, char** argv) {
  FILE* f;
  double hdr[6], scal[3], tail[3];
  double *R_r, *x_r, *J_r, *p, *p_d, *th, *G, *u, *p_hat, *z_hat, *td, *Gd;
  double *x, *params, *x_a, *x_b, *info, *work;
  long long* iwork;
  long i, n_w, n_iw, n_rk4, n_euler;
  int ret;
  double dret;
  if (argc != 2) fail("usage: harness INPUT_FILE");
  f = fopen(argv[1], "r");
  if (!f) fail("cannot open the input file");
  read_into(f, hdr, 6, "sizes");
  if ((long)hdr[0] != HP || (long)hdr[1] != HNR || (long)hdr[2] != HN || (long)hdr[3] != HNX ||
      (long)hdr[4] != HNPAR || (long)hdr[5] != HNINFO)
    fail("the input sizes do not match the kernel header");

  n_w = K(_work_size)();
  n_iw = K(_iwork_size)();
  if (n_w <= 0 || n_iw <= 0) fail("non-positive work size");
  work = vec(n_w);
  iwork = (long long*)malloc(sizeof(long long) * (size_t)n_iw);
  if (!iwork) fail("out of memory");
  for (i = 0; i < n_iw; ++i) iwork[i] = 0x5a5a5a5a5a5aLL;

  R_r = vec(9); x_r = vec(3); J_r = vec(36); p = vec(HNR); p_d = vec(HNR); th = vec(HP);
  G = vec((long)HP * HP);
  read_into(f, R_r, 9, "R_r"); read_into(f, x_r, 3, "x_r"); read_into(f, J_r, 36, "J_r");
  read_into(f, p, HNR, "p"); read_into(f, p_d, HNR, "p_d"); read_into(f, th, HP, "theta_hat");
  read_into(f, G, (long)HP * HP, "Gamma"); read_into(f, scal, 3, "k alpha u_max");
  u = vec(6); p_hat = vec(HNR); z_hat = vec(HN); td = vec(HP); Gd = vec((long)HP * HP);
  ret = K(_controller_step)(R_r, x_r, J_r, p, p_d, th, G, scal[0], scal[1], scal[2],
                            u, p_hat, z_hat, td, Gd, work, iwork);
  dret = (double)ret;
  print("sizes", hdr, 6);
  print("ret", &dret, 1);
  print("u", u, 6); print("p_hat", p_hat, HNR); print("z_hat", z_hat, HN);
  print("theta_dot", td, HP); print("Gamma_dot", Gd, (long)HP * HP);

  x = vec(HNX); params = vec(HNPAR);
  read_into(f, x, HNX, "x"); read_into(f, params, HNPAR, "params"); read_into(f, tail, 3, "dt n_rk4 n_euler");
  fclose(f);
  n_rk4 = (long)tail[1];
  n_euler = (long)tail[2];
  x_a = vec(HNX); x_b = vec(HNX); info = vec(HNINFO);
  for (i = 0; i < 2; ++i) {
    long s, n_steps = i == 0 ? n_rk4 : n_euler;
    memcpy(x_a, x, sizeof(double) * HNX);
    for (s = 0; s < n_steps; ++s) {
      double* t;
      long j;
      for (j = 0; j < HNINFO; ++j) info[j] = nan("");
      for (j = 0; j < n_w; ++j) work[j] = nan("");   /* no step may rely on old work */
      if (K(_sim_step)(x_a, params, tail[0], i, x_b, info, work, iwork) != 0) fail("sim_step failed");
      t = x_a; x_a = x_b; x_b = t;
    }
    print(i == 0 ? "x_rk4" : "x_euler", x_a, HNX);
    print(i == 0 ? "info_rk4" : "info_euler", info, HNINFO);
  }
  free(R_r); free(x_r); free(J_r); free(p); free(p_d); free(th); free(G);
  free(u); free(p_hat); free(z_hat); free(td); free(Gd);
  free(x); free(params); free(x_a); free(x_b); free(info); free(work); free(iwork);
  return 0;
}
