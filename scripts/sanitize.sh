#!/usr/bin/env bash
# The sanitizer and fuzzing build: clang, AddressSanitizer and UBSan on every
# target, the libFuzzer harnesses of tests/fuzz, in build-san/ beside the normal build.
#   scripts/sanitize.sh replay           each harness over its corpus and its past findings
#                                        once, nothing random (the test command's stage)
#   scripts/sanitize.sh fuzz [SECONDS]   each harness's corpus once, then a bounded fuzz run
#                                        of SECONDS per harness (default 45)
#   scripts/sanitize.sh test             the whole ctest suite under the sanitizers
#   scripts/sanitize.sh tsan             the C API's multi-threaded test under ThreadSanitizer
#                                        (build-tsan/)
# Installs clang, its runtime libraries (libFuzzer, sanitizers), its OpenMP and llvm-14
# (llvm-symbolizer, without which a report's stack is raw addresses and tests/fuzz/lsan.supp's
# suppressions by function cannot match) when missing; safe to rerun.
set -euo pipefail
cd "$(dirname "$0")/.."
what=${1:-fuzz}
scripts/deps.sh --only clang libclang-rt-14-dev libomp-14-dev llvm-14
export ASAN_SYMBOLIZER_PATH=$(command -v llvm-symbolizer-14 || command -v llvm-symbolizer || true)
if [ "$what" = tsan ]; then
  # ThreadSanitizer cannot share a build with ASan: its own folder, only the C API tests.
  # OpenMP's pool is not instrumented, so its teams are one thread here.
  cmake -S . -B build-tsan -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ \
    -DFITMAT_TSAN=ON >/dev/null
  cmake --build build-tsan --target fitmat_capi_tests fitmat
  OMP_NUM_THREADS=1 TSAN_OPTIONS="halt_on_error=1:second_deadlock_stack=1:ignore_noninstrumented_modules=1" build-tsan/tests/fitmat_capi_tests "*several threads*"
  exit
fi
cmake -S . -B build-san -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ \
  -DFITMAT_SANITIZE=ON -DFITMAT_FUZZ=ON >/dev/null
harnesses=(ply experiment material scan_memory)
if [ "$what" = fuzz ] || [ "$what" = replay ]; then
  cmake --build build-san --target "${harnesses[@]/#/fuzz_}"   # only what the fuzzers need
else
  cmake --build build-san
fi

# Leaks inside Mesa's and LLVM's drivers (lavapipe), which fitmat cannot free, are
# suppressed by library; fitmat's own are reported.
export LSAN_OPTIONS="suppressions=$PWD/tests/fuzz/lsan.supp:print_suppressions=0"
export ASAN_OPTIONS="detect_leaks=1:abort_on_error=0:strict_string_checks=1"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"

case "$what" in
  test)
    # Leak checking stays with the fuzz runs (cpu backend). Here `auto` often picks lavapipe
    # (ASan slows the cpu path more), whose JIT-compiled shaders allocate from code LSan
    # cannot name ("<unknown module>"), so no suppression can single them out.
    # The statistical cases (Catch2 tag [slow]) are left out: they run the code of the fast
    # diagnosis and fit tests for minutes each, ten times slower under ASan, where together
    # they would take hours. scripts/test.sh runs them without sanitizers. Their names come from
    # the test binary, each escaped for ctest's regular expressions.
    # Catch2 v2 exits from a listing with the number of tests it listed, so that code is
    # checked against the count instead of read as a failure.
    listed=0
    names=$(build-san/tests/fitmat_tests "[slow]" --list-test-names-only | sed '/^$/d') || listed=$?
    if [ -z "$names" ] || [ "$listed" -ne "$(printf '%s\n' "$names" | wc -l)" ]; then
      echo "fitmat: listing the [slow] tests failed (exit $listed)" >&2
      exit 1
    fi
    slow="^($(printf '%s\n' "$names" | sed 's/[][().*+?^$|\\]/\\&/g' | paste -sd '|'))\$"
    # One OpenMP thread per test, two tests at once (scripts/test.sh says why).
    OMP_NUM_THREADS=1 ASAN_OPTIONS="detect_leaks=0:strict_string_checks=1" ctest --test-dir build-san --output-on-failure -j2 -E "$slow"
    ;;
  replay)
    status=0
    for h in "${harnesses[@]}"; do
      inputs=(tests/fuzz/corpus/$h)
      [ -d tests/fuzz/regressions/$h ] && inputs+=(tests/fuzz/regressions/$h)
      echo "fitmat: replaying $h's corpus and regressions"
      # -runs=0 with folders: every file in them once, and nothing else.
      if ! build-san/tests/fuzz/fuzz_$h -runs=0 -rss_limit_mb=4096 "${inputs[@]}" > "build-san/replay-$h.log" 2>&1; then
        tail -40 "build-san/replay-$h.log"
        echo "fitmat: fuzz_$h fails on a kept input (build-san/replay-$h.log)" >&2
        status=1
      fi
    done
    exit $status
    ;;
  fuzz)
    seconds=${2:-45}
    status=0
    for h in "${harnesses[@]}"; do
      work=build-san/fuzz-work/$h findings=build-san/fuzz-findings
      mkdir -p "$work" "$findings"
      corpus=(tests/fuzz/corpus/$h)
      [ -d tests/fuzz/regressions/$h ] && corpus+=(tests/fuzz/regressions/$h)
      echo "fitmat: fuzzing $h for ${seconds} s"
      if ! build-san/tests/fuzz/fuzz_$h -max_total_time="$seconds" -rss_limit_mb=4096 -max_len=65536 -print_final_stats=1 \
          -artifact_prefix="$findings/$h-" "$work" "${corpus[@]}" > "build-san/fuzz-$h.log" 2>&1; then
        tail -40 "build-san/fuzz-$h.log"
        echo "fitmat: fuzz_$h found a failure: $(ls "$findings"/$h-* 2>/dev/null | head -1)" >&2
        echo "fitmat: fix it, then keep the input as a regression: cp it to tests/fuzz/regressions/$h/" >&2
        status=1
      else
        grep -E "stat::number_of_executed_units|stat::new_units_added" "build-san/fuzz-$h.log" | tr '\n' ' '
        echo
      fi
    done
    exit $status
    ;;
  *)
    echo "usage: scripts/sanitize.sh replay | fuzz [SECONDS] | test | tsan" >&2
    exit 2
    ;;
esac
