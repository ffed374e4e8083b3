r"""A plain C cell-list reference of the standard gradient, for ``sphstudy bench --vs-c``.

Absolute pair rates move by ±30 % between days on shared machines, so the speed of
the numba passes is judged by a ratio measured in one run against this program: what
a careful C programmer writes first for :math:`\sum_b V_b A_b \nabla W_{ab}` with the
M4 cubic spline in 3D (Monaghan 2005, eq. 2.10; σ₃ = 1/π).  It buckets the particles
(targets and ghosts, as the numba pass gets them) by a counting sort into cells of
side ≥ κh = 2h, walks the 27 cells around each target in a full (not pair-symmetric)
loop and evaluates the kernel in closed form.  The build and the loop are timed
inside the program (``clock_gettime``); reading the input is not.  It is compiled
with ``gcc -O3 -march=native`` (the host's vector units, as numba's LLVM gets them),
once per working precision, and its result is checked against sphstudy's before
its time is used.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["C_SOURCE", "WHOLE_SOURCE", "compiler", "build", "build_whole", "run_reference",
           "run_whole_process"]

FLAGS = ("-O3", "-march=native", "-std=c11")

C_SOURCE = r"""
#define _GNU_SOURCE /* clock_gettime, M_PI */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

/* REAL is double or float (-DREAL=...). Input (binary, native endian):
   int64 n_all, int64 n_targets, double h, then n_all*3 REAL positions,
   n_all REAL volumes, n_all REAL values. Output: n_targets*3 REAL gradient,
   then the seconds of (cell build, gradient loop) and the pair count. */
#ifndef REAL
#define REAL double
#endif

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

int main(int argc, char **argv) {
    if (argc != 3) { fprintf(stderr, "usage: %s IN OUT\n", argv[0]); return 2; }
    FILE *in = fopen(argv[1], "rb");
    if (!in) { perror(argv[1]); return 1; }
    long long n_all, n_t; double h_in;
    if (fread(&n_all, 8, 1, in) != 1 || fread(&n_t, 8, 1, in) != 1 ||
        fread(&h_in, 8, 1, in) != 1) { fprintf(stderr, "short header\n"); return 1; }
    REAL *pos = malloc(sizeof(REAL) * 3 * n_all), *vol = malloc(sizeof(REAL) * n_all);
    REAL *val = malloc(sizeof(REAL) * n_all), *grad = calloc(3 * n_t, sizeof(REAL));
    if ((long long)fread(pos, sizeof(REAL), 3 * n_all, in) != 3 * n_all ||
        (long long)fread(vol, sizeof(REAL), n_all, in) != n_all ||
        (long long)fread(val, sizeof(REAL), n_all, in) != n_all) {
        fprintf(stderr, "short body\n"); return 1;
    }
    fclose(in);
    const REAL h = (REAL)h_in, radius = 2 * h, r2max = radius * radius;
    const REAL inv_h = 1 / h, gnorm = (REAL)(1.0 / M_PI) / (h * h * h * h);

    double t0 = now();
    double lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300};
    for (long long i = 0; i < n_all; i++)
        for (int a = 0; a < 3; a++) {
            if (pos[3 * i + a] < lo[a]) lo[a] = pos[3 * i + a];
            if (pos[3 * i + a] > hi[a]) hi[a] = pos[3 * i + a];
        }
    double side = radius * (1 + 1e-12);
    long long nc[3];
    for (int a = 0; a < 3; a++) nc[a] = (long long)((hi[a] - lo[a]) / side) + 1;
    long long ncell = nc[0] * nc[1] * nc[2];
    long long *cell = malloc(8 * n_all), *start = calloc(ncell + 1, 8), *fill = malloc(8 * ncell);
    for (long long i = 0; i < n_all; i++) {
        long long c[3];
        for (int a = 0; a < 3; a++) {
            c[a] = (long long)((pos[3 * i + a] - lo[a]) / side);
            if (c[a] >= nc[a]) c[a] = nc[a] - 1;
        }
        cell[i] = c[0] + nc[0] * (c[1] + nc[1] * c[2]);
        start[cell[i] + 1]++;
    }
    for (long long c = 0; c < ncell; c++) start[c + 1] += start[c];
    for (long long c = 0; c < ncell; c++) fill[c] = start[c];
    REAL *sp = malloc(sizeof(REAL) * 3 * n_all), *sw = malloc(sizeof(REAL) * n_all);
    for (long long i = 0; i < n_all; i++) {  /* cell-sorted copies: V_b A_b in one array */
        long long j = fill[cell[i]]++;
        for (int a = 0; a < 3; a++) sp[3 * j + a] = pos[3 * i + a];
        sw[j] = vol[i] * val[i];
    }
    double t1 = now();

    long long pairs = 0;
    for (long long t = 0; t < n_t; t++) {
        const REAL xa = pos[3 * t], ya = pos[3 * t + 1], za = pos[3 * t + 2];
        long long ct = cell[t];
        long long cx = ct % nc[0], cy = (ct / nc[0]) % nc[1], cz = ct / (nc[0] * nc[1]);
        REAL g0 = 0, g1 = 0, g2 = 0;
        for (long long z = cz - 1; z <= cz + 1; z++) {
            if (z < 0 || z >= nc[2]) continue;
            for (long long y = cy - 1; y <= cy + 1; y++) {
                if (y < 0 || y >= nc[1]) continue;
                long long x0 = cx > 0 ? cx - 1 : 0, x1 = cx + 1 < nc[0] ? cx + 1 : nc[0] - 1;
                long long row = nc[0] * (y + nc[1] * z);
                for (long long j = start[row + x0]; j < start[row + x1 + 1]; j++) {
                    REAL dx = xa - sp[3 * j], dy = ya - sp[3 * j + 1], dz = za - sp[3 * j + 2];
                    REAL r2 = dx * dx + dy * dy + dz * dz;
                    if (r2 >= r2max || r2 == 0) continue;
                    REAL r = sqrt(r2), q = r * inv_h, dw;
                    if (q < 1) dw = q * (-3 + (REAL)2.25 * q);
                    else { REAL s = 2 - q; dw = (REAL)-0.75 * s * s; }
                    REAL scale = sw[j] * gnorm * dw / r;
                    g0 += scale * dx; g1 += scale * dy; g2 += scale * dz;
                    pairs++;
                }
            }
        }
        grad[3 * t] = g0; grad[3 * t + 1] = g1; grad[3 * t + 2] = g2;
    }
    double t2 = now();
    FILE *out = fopen(argv[2], "wb");
    if (!out) { perror(argv[2]); return 1; }
    double times[2] = {t1 - t0, t2 - t1};
    fwrite(grad, sizeof(REAL), 3 * n_t, out);
    fwrite(times, 8, 2, out);
    fwrite(&pairs, 8, 1, out);
    fclose(out);
    return 0;
}
"""

# The whole case as one C process, for ``sphstudy bench --whole-run``: what sphstudy's
# `run` of a one-case campaign does that a plain program must do too.  It builds the
# perfect n³ lattice of the unit box at (i + ½)Δx, its periodic images within κh = 2h,
# A = sin(2π x) (one wavelength: h/λ = 1/(n Δx/h)), the cell list and the standard
# gradient as C_SOURCE does, then the non-dimensional L2 error against A'(x) = 2π cos(2π x)
# (the sphstudy.core.metrics definition with V = Δx³): what it prints is checked against
# sphstudy's record.  Timed from outside, as the sphstudy process is.
WHOLE_SOURCE = r"""
#define _GNU_SOURCE /* M_PI */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

int main(int argc, char **argv) {
    if (argc != 3) { fprintf(stderr, "usage: %s N DX_OVER_H\n", argv[0]); return 2; }
    const long long n = atoll(argv[1]);
    const double dx = 1.0 / n, h = dx / atof(argv[2]), radius = 2 * h, r2max = radius * radius;
    const double inv_h = 1 / h, gnorm = (1.0 / M_PI) / (h * h * h * h), k = 2 * M_PI;
    const long long n_own = n * n * n;
    /* owned particles first (gid: axis 0 fastest), then every image within the halo */
    long long cap = n_own, n_all = n_own;
    double *pos = malloc(sizeof(double) * 3 * cap), *val = malloc(sizeof(double) * cap);
    for (long long g = 0; g < n_own; g++) {
        pos[3 * g] = (g % n + 0.5) * dx;
        pos[3 * g + 1] = ((g / n) % n + 0.5) * dx;
        pos[3 * g + 2] = (g / (n * n) + 0.5) * dx;
        val[g] = sin(k * pos[3 * g]);
    }
    for (long long g = 0; g < n_own; g++) {
        int near[3][3];  /* near[a][s + 1]: the image shifted by s along a stays in the halo */
        for (int a = 0; a < 3; a++)
            for (int s = -1; s <= 1; s++) {
                double x = pos[3 * g + a] + s;
                near[a][s + 1] = x >= -radius && x < 1 + radius;
            }
        for (int sz = -1; sz <= 1; sz++)
            for (int sy = -1; sy <= 1; sy++)
                for (int sx = -1; sx <= 1; sx++) {
                    if ((!sx && !sy && !sz) || !near[0][sx + 1] || !near[1][sy + 1] ||
                        !near[2][sz + 1]) continue;
                    if (n_all == cap) {
                        cap *= 2;
                        pos = realloc(pos, sizeof(double) * 3 * cap);
                        val = realloc(val, sizeof(double) * cap);
                    }
                    pos[3 * n_all] = pos[3 * g] + sx;
                    pos[3 * n_all + 1] = pos[3 * g + 1] + sy;
                    pos[3 * n_all + 2] = pos[3 * g + 2] + sz;
                    val[n_all++] = val[g];
                }
    }
    const double vol = dx * dx * dx, lo = -radius, side = radius * (1 + 1e-12);
    long long nc = (long long)((1 + 2 * radius) / side) + 1, ncell = nc * nc * nc;
    long long *cell = malloc(8 * n_all), *start = calloc(ncell + 1, 8), *fill = malloc(8 * ncell);
    for (long long i = 0; i < n_all; i++) {
        long long c[3];
        for (int a = 0; a < 3; a++) {
            c[a] = (long long)((pos[3 * i + a] - lo) / side);
            if (c[a] >= nc) c[a] = nc - 1;
            if (c[a] < 0) c[a] = 0;
        }
        cell[i] = c[0] + nc * (c[1] + nc * c[2]);
        start[cell[i] + 1]++;
    }
    for (long long c = 0; c < ncell; c++) start[c + 1] += start[c];
    for (long long c = 0; c < ncell; c++) fill[c] = start[c];
    double *sp = malloc(sizeof(double) * 3 * n_all), *sw = malloc(sizeof(double) * n_all);
    for (long long i = 0; i < n_all; i++) {
        long long j = fill[cell[i]]++;
        for (int a = 0; a < 3; a++) sp[3 * j + a] = pos[3 * i + a];
        sw[j] = vol * val[i];
    }
    double sq_error = 0, volume = 0;
    long long pairs = 0;
    for (long long t = 0; t < n_own; t++) {
        const double xa = pos[3 * t], ya = pos[3 * t + 1], za = pos[3 * t + 2];
        long long ct = cell[t], cx = ct % nc, cy = (ct / nc) % nc, cz = ct / (nc * nc);
        double g0 = 0, g1 = 0, g2 = 0;
        for (long long z = cz - 1; z <= cz + 1; z++) {
            if (z < 0 || z >= nc) continue;
            for (long long y = cy - 1; y <= cy + 1; y++) {
                if (y < 0 || y >= nc) continue;
                long long x0 = cx > 0 ? cx - 1 : 0, x1 = cx + 1 < nc ? cx + 1 : nc - 1;
                long long row = nc * (y + nc * z);
                for (long long j = start[row + x0]; j < start[row + x1 + 1]; j++) {
                    double dx_ = xa - sp[3 * j], dy = ya - sp[3 * j + 1], dz = za - sp[3 * j + 2];
                    double r2 = dx_ * dx_ + dy * dy + dz * dz;
                    if (r2 >= r2max || r2 == 0) continue;
                    double r = sqrt(r2), q = r * inv_h, dw;
                    if (q < 1) dw = q * (-3 + 2.25 * q);
                    else { double s = 2 - q; dw = -0.75 * s * s; }
                    double scale = sw[j] * gnorm * dw / r;
                    g0 += scale * dx_; g1 += scale * dy; g2 += scale * dz;
                    pairs++;
                }
            }
        }
        double e0 = g0 - k * cos(k * xa);
        sq_error += vol * (e0 * e0 + g1 * g1 + g2 * g2);
        volume += vol;
    }
    printf("%.17g %lld %lld\n", sqrt(sq_error / volume) / k, pairs, n_all);
    return 0;
}
"""


def compiler() -> str | None:
    """The C compiler ``bench --vs-c`` uses ($CC, else gcc, else cc), or None."""
    for name in (os.environ.get("CC"), "gcc", "cc"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def build(dtype, directory: Path | None = None) -> Path:
    """Compile the reference for ``dtype`` (float64 or float32) once; return the executable.

    The executable is kept under ``directory`` (default the system temporary directory),
    named by a digest of the source, the compiler and its flags.
    """
    real = {"float64": "double", "float32": "float"}[np.dtype(dtype).name]
    return _compile(C_SOURCE, (*FLAGS, f"-DREAL={real}"), f"gradient-{real}", directory)


def _compile(source_text: str, flags, stem: str, directory: Path | None) -> Path:
    """The executable of ``source_text`` under ``directory``, named by a digest of the
    source, the compiler and its flags, compiled when it is not there yet."""
    cc = compiler()
    if cc is None:
        raise RuntimeError("no C compiler found ($CC, gcc or cc)")
    digest = hashlib.sha256((source_text + cc + " ".join(flags)).encode()).hexdigest()[:16]
    directory = Path(directory or tempfile.gettempdir()) / "sphstudy-c-reference"
    directory.mkdir(parents=True, exist_ok=True)
    exe = directory / f"{stem}-{digest}"
    if not exe.exists():
        source = directory / f"{stem}-{digest}.c"
        source.write_text(source_text)
        partial = exe.with_suffix(f".{os.getpid()}.tmp")
        done = subprocess.run([cc, *flags, str(source), "-o", str(partial), "-lm"],
                              capture_output=True, text=True)  # fmt: skip
        if done.returncode:
            raise RuntimeError(f"{cc} failed on the C reference:\n{done.stderr}")
        os.replace(partial, exe)  # never a half-written executable under the final name
    return exe


def build_whole(directory: Path | None = None) -> Path:
    """Compile :data:`WHOLE_SOURCE` once (float64, the flags of :func:`build`); the executable."""
    return _compile(WHOLE_SOURCE, FLAGS, "whole-run", directory)


def run_whole_process(n: int, dx_over_h: float, exe: Path) -> dict:
    """Run the whole-case C process once: ``{"seconds"`` (from outside), ``"l2"``, ``"pairs"``,
    ``"particles"`` (owned and images)}."""
    import time

    t0 = time.perf_counter()
    done = subprocess.run([str(exe), str(n), repr(dx_over_h)], check=True, capture_output=True,
                          text=True)  # fmt: skip
    seconds = time.perf_counter() - t0
    l2, pairs, particles = done.stdout.split()
    return {"seconds": seconds, "l2": float(l2), "pairs": int(pairs), "particles": int(particles)}


def run_reference(positions, n_targets, volumes, values, h, dtype, exe: Path) -> dict:
    """Run the compiled reference on one particle set.

    Returns ``{"gradient": (n_targets, 3), "cells_seconds", "loop_seconds", "pairs"}``;
    ``pairs`` counts (target, neighbour) pairs with 0 < r < 2h.
    """
    dtype = np.dtype(dtype)
    n_all = positions.shape[0]
    with tempfile.TemporaryDirectory() as tmp:
        src, dst = Path(tmp) / "in.bin", Path(tmp) / "out.bin"
        with open(src, "wb") as f:
            np.array([n_all, n_targets], dtype=np.int64).tofile(f)
            np.array([h], dtype=np.float64).tofile(f)
            np.ascontiguousarray(positions, dtype=dtype).tofile(f)
            np.ascontiguousarray(volumes, dtype=dtype).tofile(f)
            np.ascontiguousarray(values, dtype=dtype).tofile(f)
        subprocess.run([str(exe), str(src), str(dst)], check=True, capture_output=True)
        raw = dst.read_bytes()
    size = 3 * n_targets * dtype.itemsize
    gradient = np.frombuffer(raw[:size], dtype=dtype).reshape(n_targets, 3)
    times = np.frombuffer(raw[size:size + 16], dtype=np.float64)
    pairs = int(np.frombuffer(raw[size + 16:size + 24], dtype=np.int64)[0])
    return {"gradient": gradient.copy(), "cells_seconds": float(times[0]),
            "loop_seconds": float(times[1]), "pairs": pairs}
