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
#   - every symbol libhexgrad.a and libhexgrad.so export, and every type, tag, enum constant
#     and macro the installed headers declare, has the hg_ (HG_) prefix: any other fails the
#     check, the names printed (HG_INSTALL_CHECK_LIST=FILE also saves them);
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

# ---- names: every exported symbol, public type, enum constant and macro carries the hg_ prefix ----
# libhexgrad.a: the symbols its objects define for other objects to see (global or weak, default
# visibility). The one allowance: weak instances of the C++ standard library's templates that
# mesh/image/dicom.o (DCMTK's API is C++) cannot hide, since libstdc++ declares namespace std visible;
# vague linkage, so a program's own copy of the same instance wins and nothing can clash.
readelf -sW "$prefix/lib/libhexgrad.a" |
  awk '$1 ~ /^[0-9]+:$/ && ($5 == "GLOBAL" || $5 == "WEAK" || $5 == "UNIQUE") &&
       ($6 == "DEFAULT" || $6 == "PROTECTED") && $7 != "UND" && $4 != "FILE" && $4 != "SECTION" {print $5, $8}' |
  sort -u > "$work/syms"
awk '$2 !~ /^hg_/ && !($1 == "WEAK" && $2 ~ /^_Z(T[VIS])?(N[KVR]*)?St/) {print $2}' "$work/syms" > "$work/nonhg"
n_std=$(awk '$2 !~ /^hg_/ && $1 == "WEAK" && $2 ~ /^_Z(T[VIS])?(N[KVR]*)?St/' "$work/syms" | wc -l)
# libhexgrad.so: its dynamic symbol table (lib/hexgrad.map keeps only hg_*)
nm -D --defined-only "$prefix/lib/libhexgrad.so" | awk '{print $NF}' | grep -v '^hg_' | sed 's/^/libhexgrad.so: /' >> "$work/nonhg" || true
# the installed headers as a compiler reads them: typedef names, struct/union/enum tags they
# define, enum constants (lower case must start hg_, upper case HG_), macros (HG_ or HEXGRAD_)
find "$prefix/include/hexgrad" -name '*.h' | sort | sed "s|^$prefix/include/||; s|.*|#include <&>|" > "$work/all.c"
cc -std=c11 -E -dD -I"$prefix/include" "$work/all.c" |
  awk -v inc="\"$prefix/include/hexgrad/" '/^# [0-9]+ "/ {keep = index($3, inc) == 1; next} keep' > "$work/pub.i"
grep -v '^#' "$work/pub.i" | perl -0777 -ne '
  s/"(?:\\.|[^"\\])*"//g; s/\x27(?:\\.|[^\x27\\])*\x27//g;
  my @t = /([A-Za-z_]\w*|\S)/g; my (@names, $depth, $start);
  $depth = 0; $start = 0;
  for (my $i = 0; $i < @t; $i++) {
    my $x = $t[$i];
    if ($x =~ /^(struct|union|enum)$/ && $t[$i+1] =~ /^[A-Za-z_]\w*$/ &&
        ($t[$i+2] eq "{" || ($t[$start] eq "typedef" && $depth == 0))) { push @names, "tag $t[$i+1]"; }
    if ($x eq "enum") {                       # its constants
      my $j = $i + 1; $j++ while $j < @t && $t[$j] ne "{" && $t[$j] ne ";" && $t[$j] ne ")";
      if ($t[$j] eq "{") { my $d = 0;
        for (; $j < @t; $j++) { my $y = $t[$j];
          if ($y =~ /^[{(\[]$/) { $d++ } elsif ($y =~ /^[})\]]$/) { last if --$d == 0 }
          elsif ($d == 1 && $y =~ /^[A-Za-z_]\w*$/ && $t[$j-1] =~ /^[{,]$/) { push @names, "enum-constant $y" } } }
    }
    if ($x eq "{" || $x eq "(" || $x eq "[") { $depth++ } elsif ($x eq "}" || $x eq ")" || $x eq "]") { $depth-- }
    elsif ($x eq ";" && $depth == 0) {
      if ($t[$start] eq "typedef") {           # typedef ... NAME;  typedef R (*NAME)(...);
        my ($name, $d) = (undef, 0);
        for (my $k = $start; $k < $i; $k++) { my $y = $t[$k];
          if ($y =~ /^[{(\[]$/) { $d++ } elsif ($y =~ /^[})\]]$/) { $d-- }
          elsif ($d == 1 && $y eq "*" && $t[$k-1] eq "(" && $t[$k+2] eq ")" && !defined $name) { $name = $t[$k+1] } }
        if (!defined $name) { my $k = $i - 1; while ($t[$k] eq "]") { $k-- while $t[$k] ne "["; $k-- } $name = $t[$k] }
        push @names, "type $name";
      }
      $start = $i + 1;
    } elsif ($x eq "}" && $depth == 0) { $start = $i + 1 unless $t[$start] eq "typedef" }
  }
  my %seen; print "$_\n" for grep { !$seen{$_}++ } @names;
' > "$work/decls"
# (the #define lines of the hexgrad headers themselves, which cc -E -dD keeps in place)
sed -n 's/^#define \([A-Za-z_][A-Za-z0-9_]*\).*/macro \1/p' "$work/pub.i" | sort -u >> "$work/decls"
awk '($1 == "macro" || ($1 == "enum-constant" && $2 ~ /^[A-Z0-9_]+$/)) && $2 !~ /^(HG|HEXGRAD)_/ {print $1 ": " $2; next}
     $1 != "macro" && !($1 == "enum-constant" && $2 ~ /^[A-Z0-9_]+$/) && $2 !~ /^hg_/ {print $1 ": " $2}' "$work/decls" >> "$work/nonhg"
n_syms=$(wc -l < "$work/syms")
echo "install_check: libhexgrad.a exports $n_syms symbols ($n_std of them weak C++ standard-library template instances from mesh/image/dicom.o); libhexgrad.so $(nm -D --defined-only "$prefix/lib/libhexgrad.so" | wc -l); the installed headers declare $(wc -l < "$work/decls") public names"
if [ -n "${HG_INSTALL_CHECK_LIST:-}" ]; then cp "$work/nonhg" "$HG_INSTALL_CHECK_LIST"; fi
if [ -s "$work/nonhg" ]; then
  sed 's/^/  /' "$work/nonhg" >&2
  fail "$(wc -l < "$work/nonhg") exported symbols or public names lack the hg_ (HG_) prefix (listed above)"
fi
echo "install_check: every exported symbol, public type, enum constant and macro has the hg_ / HG_ prefix"

# ---- uninstall ----
make -s uninstall PREFIX="$prefix" >/dev/null
left=$(find "$prefix" -type f -o -type l)
[ -z "$left" ] || fail "make uninstall left: $left"
echo "install_check: ok"
