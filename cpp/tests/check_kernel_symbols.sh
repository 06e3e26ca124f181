#!/usr/bin/env bash
# The per-level kernel objects may define no symbol that another file could also define (an inline function or
# template instantiation, emitted weak in several objects): the linker keeps one copy, possibly one compiled for
# a higher level, and a CPU without that level would die with an illegal instruction in code it was never meant to
# run. Every symbol a kernel object defines must live in its level's namespace, nefsac::kernels::<level>.
# Usage: check_kernel_symbols.sh NM LIBRARY...
set -euo pipefail
nm_tool=$1; shift
status=0 checked=0
for lib in "$@"; do
  tmp=$(mktemp -d)
  (cd "$tmp" && ar x "$lib")
  for obj in "$tmp"/*_generic.cpp.o "$tmp"/*_avx2.cpp.o "$tmp"/*_avx512.cpp.o "$tmp"/*_avx512bf16.cpp.o "$tmp"/*_amx.cpp.o; do
    [ -e "$obj" ] || continue
    checked=$((checked + 1))
    level=$(basename "$obj" .cpp.o); level=${level##*_}
    # local (lower-case t/r/d/b) symbols cannot clash; keep only global ones
    bad=$("$nm_tool" -C --defined-only "$obj" | awk '$2 ~ /^[TWVuRDB]$/' | cut -d' ' -f3- |
          grep -v -E "^((typeinfo|typeinfo name|vtable) for )?nefsac::kernels::${level}::|^DW\.ref\.__gxx_personality_v0$" || true)
    if [ -n "$bad" ]; then
      echo "$(basename "$obj"): symbols outside nefsac::kernels::${level}:"; echo "$bad" | head -20; status=1
    fi
  done
  rm -rf "$tmp"
done
echo "kernel objects checked: $checked"
[ "$checked" -gt 0 ] || { echo "no kernel objects found"; exit 1; }
exit $status
