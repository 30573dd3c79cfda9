#!/usr/bin/env bash
# The suite (or part of it) under other BLAS kernels, BLAS thread counts and XLA CPU code generation.
#
# A tolerance that holds on one CPU only is a tolerance that does not follow from the problem: this runs the
# tests as other machines would, one variant after the other, and prints one line per variant.
#
#   tools/numerics_matrix.sh                      # the numerically tight files (NUMERIC below), every variant
#   tools/numerics_matrix.sh tests                # the whole suite, every variant (about 12 min each, 2 cores)
#   VARIANTS="zen threads2" tools/numerics_matrix.sh tests/test_tracked.py
#
# Variants (names for VARIANTS):
#   default        the machine's own kernel, one BLAS thread (as `make test`)
#   haswell zen prescott skylakex
#                  OPENBLAS_CORETYPE=<kernel>, one BLAS thread (skylakex only where the CPU has AVX-512:
#                  OpenBLAS dies of an illegal instruction without it, so it is skipped there)
#   threads2       two BLAS threads (OPENBLAS_NUM_THREADS=2, OMP_NUM_THREADS=2)
#   xla-avx        XLA's CPU code generated for AVX at most (XLA_FLAGS=--xla_cpu_max_isa=AVX)
#   xla-1thread    XLA without its multi-threaded Eigen kernels (--xla_cpu_multi_thread_eigen=false)
#
# Logs go to ${OUT:-/tmp/jaxupdate-numerics}/<variant>.log; the exit status is that of the worst variant.
set -uo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
OUT=${OUT:-/tmp/jaxupdate-numerics}
mkdir -p "$OUT"
NUMERIC="tests/test_sensitivity.py tests/test_sensitivity3d.py tests/test_tracked.py tests/test_cluster.py
tests/test_correction.py tests/test_uncertainty.py tests/test_joint.py tests/test_joint2d.py tests/test_sparse.py
tests/test_interval.py tests/test_modal.py tests/test_frame3d.py tests/test_links3d.py tests/test_observers3d.py
tests/test_identify.py tests/test_updated.py"
TARGETS=${*:-$NUMERIC}
ALL="default haswell zen prescott skylakex threads2 xla-avx xla-1thread"
status=0
for v in ${VARIANTS:-$ALL}; do
  env_=(OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1)
  case $v in
    default) ;;
    haswell) env_+=(OPENBLAS_CORETYPE=Haswell) ;;
    zen) env_+=(OPENBLAS_CORETYPE=Zen) ;;
    prescott) env_+=(OPENBLAS_CORETYPE=Prescott) ;;
    skylakex)
      if ! grep -q avx512f /proc/cpuinfo; then echo "skylakex: skipped (no AVX-512 on this CPU)"; continue; fi
      env_+=(OPENBLAS_CORETYPE=SkylakeX) ;;
    threads2) env_=(OPENBLAS_NUM_THREADS=2 OMP_NUM_THREADS=2) ;;
    xla-avx) env_+=(XLA_FLAGS=--xla_cpu_max_isa=AVX) ;;
    xla-1thread) env_+=(XLA_FLAGS=--xla_cpu_multi_thread_eigen=false) ;;
    *) echo "unknown variant $v" >&2; exit 2 ;;
  esac
  start=$(date +%s)
  # shellcheck disable=SC2086
  env "${env_[@]}" "$PY" -m pytest -q -n auto --dist loadfile -p no:cacheprovider $TARGETS >"$OUT/$v.log" 2>&1
  rc=$?
  [ $rc -gt $status ] && status=$rc
  echo "$v (${env_[*]}): $(tail -n 1 "$OUT/$v.log" | tr -d '=') [$(( $(date +%s) - start )) s, rc $rc]"
done
exit $status
