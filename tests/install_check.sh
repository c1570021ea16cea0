#!/usr/bin/env bash
# The library as a program outside this repository sees it (issue 18), run by `make
# install-check` and CI: install into a temporary prefix, then, through pkg-config alone
# (PKG_CONFIG_PATH=prefix/lib/pkgconfig):
#   - every installed header compiles on its own with only -I prefix/include, and includes
#     nothing outside prefix/include/hexgrad but system headers; hexgrad.h leaves out the
#     op-author API (tensor/op.h);
#   - every example (examples/*.c, copied out of the tree) builds against the shared library
#     and runs; one also against the static archive;
#   - idle OpenMP threads sleep in a program linking libhexgrad.so with OMP_WAIT_POLICY unset
#     (libgomp's spin count, OMP_DISPLAY_ENV=verbose, is 0), the environment the program sees
#     is its own, and a policy the user chose is kept;
#   - the exported symbols and public types lacking the hg_ prefix are counted and listed
#     (reported, not yet failed on: they are renamed later);
#   - make uninstall removes every installed file.
# Any other failure fails the script.
set -euo pipefail   # (no `| grep -q`: the writer's SIGPIPE would fail the pipeline)
cd "$(dirname "$0")/.."
root=$PWD
work=$(mktemp -d /tmp/hexgrad_install_check.XXXXXX)
trap 'rm -rf "$work"' EXIT
prefix=$work/prefix
fail() { echo "install_check: FAIL: $*" >&2; exit 1; }

make -s -j2 install PREFIX="$prefix" >/dev/null
export PKG_CONFIG_PATH=$prefix/lib/pkgconfig
export OPENBLAS_NUM_THREADS=1
pkg-config --exists hexgrad || fail "pkg-config does not find hexgrad.pc"
cflags=$(pkg-config --cflags hexgrad)
libs=$(pkg-config --libs hexgrad)
echo "install_check: pkg-config --cflags --libs hexgrad = $cflags $libs"
for f in lib/libhexgrad.a lib/libhexgrad.so lib/libhexgrad.so.0 lib/libhexgrad_omp.so.0 \
         include/hexgrad/hexgrad.h include/hexgrad/tensor/op.h lib/pkgconfig/hexgrad.pc; do
  [ -e "$prefix/$f" ] || fail "not installed: $f"
done
[ "$(readelf -d "$prefix/lib/libhexgrad.so" | sed -n 's/.*SONAME.*\[\(.*\)\]/\1/p')" = libhexgrad.so.0 ] ||
  fail "libhexgrad.so has no soname libhexgrad.so.0"

# ---- headers: each on its own (-I prefix/include only), in C11 with warnings as errors ----
n_headers=0
while IFS= read -r h; do
  rel=${h#"$prefix/include/"}
  printf '#include <%s>\n' "$rel" > "$work/h.c"
  cc -std=c11 -Wall -Wextra -Werror -Wno-unused-parameter -fsyntax-only -I"$prefix/include" "$work/h.c" 2> "$work/h.err" ||
    { cat "$work/h.err" >&2; fail "$rel does not compile on its own"; }
  # what it includes: the installed headers and system headers, nothing else
  cc -std=c11 -MM -I"$prefix/include" "$work/h.c" | tr ' \\' '\n\n' | grep -v -e '^$' -e ':$' -e '/h\.c$' |
    while IFS= read -r dep; do
      case $(realpath -m "$dep") in "$prefix"/include/hexgrad/*|/usr/*) ;;
        *) fail "$rel includes $dep, outside the installation" ;; esac
    done
  n_headers=$((n_headers + 1))
done < <(find "$prefix/include/hexgrad" -name '*.h' | sort)
echo "install_check: $n_headers installed headers compile on their own"
printf '#include <hexgrad/hexgrad.h>\n' > "$work/h.c"
if cc -std=c11 -E $cflags "$work/h.c" | grep -e 'hg_record' -e 'struct hg_node {' >/dev/null; then
  fail "hexgrad.h exposes the op-author API (hg_record, struct hg_node)"
fi

# ---- examples, copied out of the tree, built by pkg-config alone ----
mkdir -p "$work/ex"
n_examples=0
for src in examples/*.c; do
  name=$(basename "$src" .c)
  cp "$src" "$work/ex/"
  (cd "$work/ex" && cc -std=c11 -Wall -Wextra -o "$name" "$name.c" $cflags $libs) ||
    fail "example $name does not build against the installation"
  (cd "$work/ex" && LD_LIBRARY_PATH=$prefix/lib ./"$name" > "$name.out" 2>&1) ||
    { cat "$work/ex/$name.out" >&2; fail "example $name failed"; }
  if grep -q 'gradcheck: ' "$work/ex/$name.out" && ! grep -q 'gradcheck: ok' "$work/ex/$name.out"; then
    cat "$work/ex/$name.out" >&2; fail "example $name: its gradient check failed"
  fi
  LD_LIBRARY_PATH=$prefix/lib ldd "$work/ex/$name" | grep "$prefix/lib/libhexgrad.so.0" >/dev/null ||
    fail "example $name is not linked to the installed libhexgrad.so"
  n_examples=$((n_examples + 1))
done
[ -s "$work/ex/fit_ellipsoid.vtu" ] || fail "fit_ellipsoid wrote no .vtu"
# the static archive: the same link line with --static, the archive named instead of -lhexgrad
static_libs=$(pkg-config --static --libs hexgrad | sed 's/-lhexgrad\b/-l:libhexgrad.a/')
# (it still needs the small libhexgrad_omp.so at run time: see lib/omp_passive.c)
for name in mlp fit_ellipsoid; do
  (cd "$work/ex" && cc -std=c11 -o "${name}_static" "$name.c" $cflags $static_libs &&
   LD_LIBRARY_PATH=$prefix/lib ./"${name}_static" > "${name}_static.out" 2>&1) ||
    fail "$name does not build or run against libhexgrad.a ($static_libs)"
  grep -q 'gradcheck: ok' "$work/ex/${name}_static.out" || fail "$name on libhexgrad.a: its gradient check failed"
  if LD_LIBRARY_PATH=$prefix/lib ldd "$work/ex/${name}_static" | grep 'libhexgrad\.so' >/dev/null; then
    fail "${name}_static links the shared libhexgrad"
  fi
done
echo "install_check: $n_examples examples built and run against the installation, shared and static"

# ---- idle OpenMP threads sleep without the user setting anything ----
cat > "$work/omp.c" <<'EOF'
#include <hexgrad/hexgrad.h>
#include <stdio.h>
#include <stdlib.h>
int main(void) {
    hg_ctx *c = hg_ctx_new(0, 0);
    const char *p = getenv("OMP_WAIT_POLICY");
    printf("OMP_WAIT_POLICY in the program: %s\n", p ? p : "(unset)");
    hg_ctx_free(c);
    return 0;
}
EOF
cc -std=c11 -o "$work/omp" "$work/omp.c" $cflags $libs
spin() { env "$@" LD_LIBRARY_PATH="$prefix/lib" OMP_DISPLAY_ENV=verbose "$work/omp" 2>&1 |
         sed -n "s/.*GOMP_SPINCOUNT = '\([0-9]*\)'.*/\1/p"; }
[ "$(spin -u OMP_WAIT_POLICY -u GOMP_SPINCOUNT)" = 0 ] ||
  fail "OMP_WAIT_POLICY unset: libgomp spins ($(spin -u OMP_WAIT_POLICY -u GOMP_SPINCOUNT)), idle threads should sleep"
[ "$(spin OMP_WAIT_POLICY=active)" != 0 ] || fail "OMP_WAIT_POLICY=active was overridden"
# (a program linking libhexgrad.a loads libgomp only if it uses a parallel kernel: the fit does)
[ "$(cd "$work/ex" && env -u OMP_WAIT_POLICY -u GOMP_SPINCOUNT LD_LIBRARY_PATH="$prefix/lib" OMP_DISPLAY_ENV=verbose \
     ./fit_ellipsoid_static x.vtu 1 2>&1 |
     sed -n "s/.*GOMP_SPINCOUNT = '\([0-9]*\)'.*/\1/p")" = 0 ] ||
  fail "linked with libhexgrad.a (pkg-config --static), OMP_WAIT_POLICY unset: libgomp spins"
env -u OMP_WAIT_POLICY LD_LIBRARY_PATH="$prefix/lib" "$work/omp" | grep '(unset)' >/dev/null ||
  fail "the program sees an OMP_WAIT_POLICY it did not set"
echo "install_check: OMP_WAIT_POLICY unset -> GOMP_SPINCOUNT 0 (passive), shared and static links; a user's choice is kept; the environment is restored"

# ---- names: exported symbols and public types without the hg_ prefix (renamed later) ----
nm -g --defined-only "$prefix/lib/libhexgrad.a" 2>/dev/null | awk 'NF == 3 {print $3}' | sort -u > "$work/syms"
grep -v -e '^hg_' -e '^HG_' "$work/syms" > "$work/nonhg" || true
n_syms=$(wc -l < "$work/syms"); n_non=$(wc -l < "$work/nonhg")
n_cxx=$(grep -c '^_Z' "$work/nonhg" || true)
echo "install_check: libhexgrad.a exports $n_syms symbols; $n_non lack the hg_ prefix ($n_cxx of them C++, from mesh/image/dicom.cc):"
grep -v '^_Z' "$work/nonhg" | sed 's/_.*//' | sort | uniq -c | sort -rn | awk '{printf "  %s_* %d", $2, $1} END {print ""}'
nm -D --defined-only "$prefix/lib/libhexgrad.so" | awk '{print $3}' | grep -v -e '^hg_' -e '^HG_' -e '^_init$' -e '^_fini$' |
  wc -l | xargs printf 'install_check: libhexgrad.so exports %s dynamic symbols without hg_\n'
find "$prefix/include/hexgrad" -name '*.h' -exec cat {} + |
  grep -o -E '^typedef (struct|enum|union)?[^;({]*\b[A-Za-z_][A-Za-z0-9_]*;|^typedef .*\} *[A-Za-z_][A-Za-z0-9_]*;' |
  grep -o -E '[A-Za-z_][A-Za-z0-9_]*;$' | tr -d ';' | grep -v '^hg_' | sort -u > "$work/types" || true
find "$prefix/include/hexgrad" -name '*.h' -exec cat {} + |
  grep -o -E '^\} *[A-Za-z_][A-Za-z0-9_]*;' | grep -o -E '[A-Za-z_][A-Za-z0-9_]*' | grep -v '^hg_' |
  sort -u >> "$work/types" || true
sort -u "$work/types" -o "$work/types"
echo "install_check: $(wc -l < "$work/types") public types lack the hg_ prefix: $(tr '\n' ' ' < "$work/types")"
if [ -n "${HG_INSTALL_CHECK_LIST:-}" ]; then cp "$work/nonhg" "$HG_INSTALL_CHECK_LIST"; fi

# ---- uninstall ----
make -s uninstall PREFIX="$prefix" >/dev/null
left=$(find "$prefix" -type f -o -type l)
[ -z "$left" ] || fail "make uninstall left: $left"
echo "install_check: ok"
