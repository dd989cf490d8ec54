"""The C timing program of ``vsgen bench``: a loop over the generated kernel, compiled
against the very library the C backend loads, so that C figures carry no Python overhead.
Batches are timed in process CPU time (the program is single-threaded), so that the other
processes of a shared machine do not count as the kernel's time."""
from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np

TIMING_C = r"""/* vsgen bench: a timing loop over the generated kernel (written by vsgen bench). */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "@P@_kernel.h"
#include "@P@_functions.h"

#define P @P@_P
#define NR @P@_NR
#define NPTS @P@_N
#define NX @P@_N_STATE
#define NPAR @P@_N_PARAMS
#define NINFO @P@_N_INFO

static double now_s(void) {   /* CPU time: a shared machine's other processes do not count */
  struct timespec ts;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

int main(int argc, char** argv) {
  const size_t n_in = 9 + 3 + 36 + NR + NR + P + (size_t)P * P + 3 + NX + NPAR;
  double *buf, *R, *xr, *J, *p, *pd, *th, *G, *x, *par, k, alpha, umax;
  double *work, *cw, *nz, *Gd, *xn, u[6], ph[NR], zh[NPTS], td[P], info[NINFO], sink = 0.0;
  long long *iwork, *ciw, sz_arg, sz_res, sz_iw, sz_w;
  const double** carg;
  double** cres;
  long n_inner, n_batch, b, i;
  int mode;
  FILE* f;
  if (argc != 5) {
    fprintf(stderr, "usage: %s step|core|rhs|sim n_inner n_batches inputs.bin\n", argv[0]);
    return 2;
  }
  if (!strcmp(argv[1], "step")) mode = 0;
  else if (!strcmp(argv[1], "core")) mode = 1;
  else if (!strcmp(argv[1], "rhs")) mode = 3;
  else if (!strcmp(argv[1], "sim")) mode = 4;
  else { fprintf(stderr, "unknown mode %s\n", argv[1]); return 2; }
  n_inner = atol(argv[2]);
  n_batch = atol(argv[3]);
  buf = malloc(n_in * sizeof(double));
  f = fopen(argv[4], "rb");
  if (!buf || !f || fread(buf, sizeof(double), n_in, f) != n_in) {
    fprintf(stderr, "cannot read %lu doubles from %s\n", (unsigned long)n_in, argv[4]);
    return 2;
  }
  fclose(f);
  R = buf; xr = R + 9; J = xr + 3; p = J + 36; pd = p + NR; th = pd + NR; G = th + P;
  k = G[(size_t)P * P]; alpha = G[(size_t)P * P + 1]; umax = G[(size_t)P * P + 2];
  x = G + (size_t)P * P + 3; par = x + NX;
  work = calloc((size_t)@P@_work_size(), sizeof(double));
  iwork = calloc((size_t)@P@_iwork_size(), sizeof(long long));
  @P@_core_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  carg = calloc((size_t)(sz_arg > 7 ? sz_arg : 7), sizeof(double*));
  cres = calloc((size_t)(sz_res > 6 ? sz_res : 6), sizeof(double*));
  cw = calloc((size_t)(sz_w > 1 ? sz_w : 1), sizeof(double));
  ciw = calloc((size_t)(sz_iw > 1 ? sz_iw : 1), sizeof(long long));
  nz = calloc(3 * (size_t)NR * P, sizeof(double));
  Gd = calloc((size_t)P * P, sizeof(double));
  xn = calloc((size_t)NX, sizeof(double));
  if (!work || !iwork || !carg || !cres || !cw || !ciw || !nz || !Gd || !xn) return 3;
  carg[0] = R; carg[1] = xr; carg[2] = J; carg[3] = p; carg[4] = pd; carg[5] = th; carg[6] = &k;
  cres[0] = u; cres[1] = ph; cres[2] = zh; cres[3] = nz; cres[4] = nz + NR * P;
  cres[5] = nz + 2 * NR * P;
  {
    for (b = 0; b < n_batch; ++b) {
      double t0 = now_s(), t1;
      switch (mode) {
        case 0:
          for (i = 0; i < n_inner; ++i)
            @P@_controller_step(R, xr, J, p, pd, th, G, k, alpha, umax, u, ph, zh, td, Gd, work,
                                iwork);
          break;
        case 1:
          for (i = 0; i < n_inner; ++i) @P@_core(carg, cres, ciw, cw, 0);
          break;
        case 3:
          for (i = 0; i < n_inner; ++i) @P@_rhs(x, par, xn, info, work, iwork);
          break;
        default:
          for (i = 0; i < n_inner; ++i) @P@_sim_step(x, par, 1e-3, 0, xn, info, work, iwork);
      }
      t1 = now_s();
      sink += u[0] + td[0] + Gd[1] + xn[7];
      printf("%.9g\n", (t1 - t0) * 1e6 / (double)n_inner);
    }
  }
  if (mode == 1) {
    @P@_core(carg, cres, ciw, cw, 0);
    printf("cu");
    for (i = 0; i < 6; ++i) printf(" %.17g", u[i]);
    printf("\ncp");
    for (i = 0; i < NR; ++i) printf(" %.17g", ph[i]);
    printf("\n");
  }
  if (mode == 0) {
    @P@_controller_step(R, xr, J, p, pd, th, G, k, alpha, umax, u, ph, zh, td, Gd, work, iwork);
    printf("u");
    for (i = 0; i < 6; ++i) printf(" %.17g", u[i]);
    printf("\ntd");
    for (i = 0; i < P; ++i) printf(" %.17g", td[i]);
    printf("\n");
  }
  fprintf(stderr, "sink %g\n", sink);
  return 0;
}
"""


class TimingProgram:
    """The C timing loop, built against one compiled library of the generated sources."""

    def __init__(self, folder: Path, prefix: str, library: Path, build: Path, name: str):
        from vsgen.runtime.backends.compile import compiler
        cc = compiler()
        src = build / "vsgen_bench_timing.c"
        src.write_text(TIMING_C.replace("@P@", prefix))
        self.exe = build / f"vsgen_bench_timing_{name}"
        self.library = library
        cmd = [cc, "-std=c99", "-O2", "-Wall", f"-I{folder}", str(src), str(library.resolve()),
               f"-Wl,-rpath,{library.resolve().parent}", "-lm", "-o", str(self.exe)]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"building the timing program failed ({' '.join(cmd)}):\n"
                               f"{proc.stderr[-3000:]}")
        self.cmd = " ".join(cmd)

    def run(self, mode: str, n_inner: int, batches: int, inputs: Path) -> tuple[list[float], dict]:
        proc = subprocess.run([str(self.exe), mode, str(n_inner), str(batches), str(inputs)],
                              capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"timing program ({mode}) failed with code {proc.returncode}: "
                               f"{proc.stderr[-2000:]}")
        samples, extra = [], {}
        for line in proc.stdout.splitlines():
            parts = line.split()
            if not parts:
                continue
            if parts[0] in ("u", "td", "cu", "cp"):
                extra[parts[0]] = np.array([float(v) for v in parts[1:]])
            else:
                samples.append(float(parts[0]))
        return samples, extra
