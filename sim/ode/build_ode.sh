#!/usr/bin/env bash
# Builds the project's ODE: 0.16.2 from Debian's own source tarball (the version Debian bookworm
# ships as libode8), double precision as Debian's, plus the tree-structured LCP solver
# (tree-lcp.patch, step_tree.h, cpgwalk_tree.h in this folder; sim/ode/README.md), as a static PIC
# library the simulator's cffi module links (sim/_build.py). Idempotent and cached: the install
# folder is named after a hash of the recipe (this script and the three files), a stamp is written
# last, and nothing is rebuilt while the stamp is there. Builds in a private folder and renames it
# into place, so concurrent runs and interrupted runs never leave a half-built library in use.
#
#   bash sim/ode/build_ode.sh            # build if needed, print the install folder
#   bash sim/ode/build_ode.sh --prefix   # only print the install folder for this recipe
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
REPO=$(cd "$HERE/../.." && pwd)

VERSION=0.16.2
URL="http://deb.debian.org/debian/pool/main/o/ode/ode_${VERSION}.orig.tar.gz"
SHA256=b26aebdcb015e2d89720ef48e0cb2e8a3ca77915f89d853893e7cc861f810f22
# Debian's ode_0.16.2-1.debian.tar.xz carries no patches to the source (only packaging), so there
# is nothing of Debian's to apply. Debian configures --enable-double-precision and builds with
# dpkg-buildflags' -O2. We keep double precision and every numerical flag that changes results:
# -O2 as Debian, no fast-math, no FMA contraction (-ffp-contract=off), so that with the tree solver
# off this library computes bit for bit what Debian's does (tests/sim/test_walk_path.py). -O3 and
# -march=x86-64-v3 were measured no faster (sim/ode/README.md), and a generic ISA keeps the build
# the same on every x86-64 machine.
CFLAGS_ODE="-O2 -fno-fast-math -ffp-contract=off -fstack-protector-strong"
CONFIGURE_ARGS=(--enable-double-precision --enable-static --disable-shared --with-pic
                --disable-demos --with-drawstuff=none --with-trimesh=none --disable-dependency-tracking)

RECIPE_FILES=("$HERE/build_ode.sh" "$HERE/tree-lcp.patch" "$HERE/step_tree.h" "$HERE/cpgwalk_tree.h")
recipe=$(cat "${RECIPE_FILES[@]}" | sha256sum | cut -c1-16)   # sim/_build.py hashes the same files
ROOT="$REPO/build/ode"
PREFIX="$ROOT/$VERSION-$recipe"

if [[ ${1:-} == --prefix ]]; then
  echo "$PREFIX"
  exit 0
fi
if [[ -f $PREFIX/.done ]]; then
  echo "$PREFIX"
  exit 0
fi

mkdir -p "$ROOT/download"
TARBALL="$ROOT/download/ode_${VERSION}.orig.tar.gz"
if [[ ! -f $TARBALL ]] || ! echo "$SHA256  $TARBALL" | sha256sum -c --status; then
  echo "build_ode: downloading $URL" >&2
  curl -fsSL --retry 3 --max-time 300 -o "$TARBALL.part" "$URL" \
    || { rm -f "$TARBALL.part"; echo "build_ode: download failed: $URL" >&2; exit 1; }
  if ! echo "$SHA256  $TARBALL.part" | sha256sum -c --status; then
    rm -f "$TARBALL.part"
    echo "build_ode: $URL does not have sha256 $SHA256; not building" >&2
    exit 1
  fi
  mv "$TARBALL.part" "$TARBALL"
fi

WORK=$(mktemp -d "$ROOT/.build-$recipe-XXXXXX")
trap 'rm -rf "$WORK"' EXIT
echo "build_ode: building ODE $VERSION with the tree LCP solver into $PREFIX (about 1-2 min)" >&2
tar xzf "$TARBALL" -C "$WORK"
SRC="$WORK/ode-$VERSION"
# in-tree build: the tarball ships a single-precision include/ode/precision.h that would shadow the
# one configure writes in an out-of-tree build
sed -i 's/\r$//' "$SRC/ode/src/step.cpp"          # CRLF in the tarball; the patch is LF
patch -s -p1 -d "$SRC" < "$HERE/tree-lcp.patch"
cp "$HERE/step_tree.h" "$SRC/ode/src/step_tree.h"
cp "$HERE/cpgwalk_tree.h" "$SRC/include/ode/cpgwalk_tree.h"
(
  cd "$SRC"
  CFLAGS="$CFLAGS_ODE" CXXFLAGS="$CFLAGS_ODE" ./configure --prefix="$WORK/install" "${CONFIGURE_ARGS[@]}" > "$WORK/configure.log" 2>&1 \
    || { tail -20 "$WORK/configure.log" >&2; echo "build_ode: configure failed" >&2; exit 1; }
  make -j"${ODE_JOBS:-$(nproc)}" > "$WORK/make.log" 2>&1 \
    || { grep -m5 -i error "$WORK/make.log" >&2; echo "build_ode: make failed" >&2; exit 1; }
  make install > "$WORK/install.log" 2>&1 || { echo "build_ode: make install failed" >&2; exit 1; }
)
cp "$HERE/cpgwalk_tree.h" "$WORK/install/include/ode/cpgwalk_tree.h"
grep -q '^#define dDOUBLE' "$WORK/install/include/ode/precision.h" \
  || { echo "build_ode: the build is not double precision" >&2; exit 1; }
{ echo "ode $VERSION $SHA256"; echo "recipe $recipe"; echo "cflags $CFLAGS_ODE"; echo "configure ${CONFIGURE_ARGS[*]}";
  echo "compiler $(g++ --version | head -1)"; } > "$WORK/install/recipe.txt"
date -u +%FT%TZ > "$WORK/install/.done"
if ! mv -T "$WORK/install" "$PREFIX" 2>/dev/null; then
  [[ -f $PREFIX/.done ]] || { echo "build_ode: could not install into $PREFIX" >&2; exit 1; }   # a concurrent build won
fi
echo "$PREFIX"
