#!/usr/bin/env bash
# Run test binaries one after another; print each one's cmocka report and a closing tally.
# Usage: run_tests.sh BUILD_DIR BIN...   (VALGRIND=1 runs each under valgrind memcheck)
set -u
build=$1; shift
# Idle OpenMP threads sleep instead of spinning (spinning halves single-threaded kernels here).
# Under valgrind one OpenMP thread: it runs threads one at a time anyway, and their hand-offs
# made test_nn_gcn take minutes instead of seconds.
default_threads=2; [ "${VALGRIND:-0}" = 1 ] && default_threads=1
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=${OMP_NUM_THREADS:-$default_threads} OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-passive}
# Under valgrind, OpenBLAS's kernels for a CPU without FMA. Valgrind emulates every FMA lane
# in a helper that reloads MXCSR twice, so the Haswell sgemm kernels (FMAs and nothing else)
# ran a tiny GCN training step 100x slower than the Sandybridge ones (390 s vs 3.4 s under
# --tool=none). Memcheck sees the same reads and writes of our buffers either way; native
# runs keep the machine's setting.
[ "${VALGRIND:-0}" = 1 ] && export OPENBLAS_CORETYPE=${VALGRIND_OPENBLAS_CORETYPE:-Sandybridge}
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1} UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
export HG_BUILD_DIR=$build
pass=0; fail=0; failed=(); times=()
for t in "$@"; do
  if [ "${VALGRIND:-0}" = 1 ]; then
    # Children (bin/valve run by the app tests) are checked too; not the external programs
    # (ccx and the tests' stand-in *ccx* scripts, strace, mpirun, coreutils),
    # nor the crash test's runs (their folders are /tmp/hg_test_crash_*): that test compares
    # weights bit for bit between runs, some of which it must start under strace (native),
    # and valgrind's CPU (no AVX-512, its own libm dispatch) rounds differently from the
    # native one. The sanitizer build checks those runs (bin/valve-san).
    cmd=(valgrind --quiet --error-exitcode=99 --leak-check=full --show-leak-kinds=definite
         --errors-for-leak-kinds=definite --trace-children=yes
         --trace-children-skip='*/strace,*ccx*,*/mpirun,*/mpiexec,*/rm,*/cp,*/mkdir,*/cmp'
         --trace-children-skip-by-arg='*hg_test_crash_*'
         "$t")
  else
    cmd=("$t")
  fi
  t0=$(date +%s.%N)
  out=$("${cmd[@]}" 2>&1); rc=$?
  t1=$(date +%s.%N)
  echo "$out"
  times+=("$(printf '%7.1f s  %s' "$(awk "BEGIN { print $t1 - $t0 }")" "$(basename "$t")")")
  n_ok=$(echo "$out" | sed -n 's/^\[  PASSED  \] \([0-9]*\) test.*/\1/p' | awk '{s+=$1} END {print s+0}')
  n_bad=$(echo "$out" | sed -n 's/^\[  FAILED  \] \([0-9]*\) test.*/\1/p' | awk '{s+=$1} END {print s+0}')
  if [ $rc -ne 0 ] && [ "$n_bad" -eq 0 ]; then n_bad=1; fi   # a crash counts as a failure
  pass=$((pass + n_ok)); fail=$((fail + n_bad))
  [ $rc -ne 0 ] && failed+=("$(basename "$t") (exit $rc)")
done
echo "time per test binary (slowest first):"
printf '%s\n' "${times[@]}" | sort -rn | head -12
[ ${#failed[@]} -gt 0 ] && printf 'failed: %s\n' "${failed[@]}"
echo "tests: $pass passed, $fail failed"
[ $fail -eq 0 ] && [ ${#failed[@]} -eq 0 ]
