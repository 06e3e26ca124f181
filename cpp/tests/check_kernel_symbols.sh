#!/usr/bin/env bash
# The per-level kernel objects may define no symbol that another file could also define (an inline function or
# template instantiation, emitted weak in several objects): the linker keeps one copy, possibly one compiled for
# a higher level, and a CPU without that level would die with an illegal instruction in code it was never meant to
# run. Every global symbol a kernel object defines must be its level's own: in nefsac::kernels::<level>, or an
# instantiation that names one of that namespace's types (e.g. a std:: template of a level-local class).
# Usage: check_kernel_symbols.sh NM OBJECT...
set -euo pipefail
nm_tool=$1; shift
status=0 checked=0
IFS=';' read -r -a objs <<< "$(IFS=';'; echo "$*")"  # CMake passes each target's objects as one ;-list
for obj in "${objs[@]}"; do
  case "$obj" in *.o) ;; *) continue ;; esac
  level=$(basename "$obj" .cpp.o); level=${level##*_}
  case "$level" in generic|avx2|avx512|avx512bf16|amx) ;; *) continue ;; esac
  checked=$((checked + 1))
  # local (lower-case) symbols cannot clash; only global ones are checked
  bad=$("$nm_tool" -C --defined-only "$obj" | awk '$2 ~ /^[TWVuRDB]$/' | cut -d' ' -f3- |
        grep -v -F "nefsac::kernels::${level}::" | grep -v -E '^DW\.ref\.__gxx_personality_v0$' || true)
  if [ -n "$bad" ]; then
    echo "$(basename "$obj"): symbols outside nefsac::kernels::${level}:"; echo "$bad" | head -20; status=1
  fi
done
echo "kernel objects checked: $checked"
[ "$checked" -gt 0 ] || { echo "no kernel objects found"; exit 1; }
exit $status
