#!/bin/sh
# Fetches DAQP's C sources (DAQP 0.11.0, MIT licence, Arnström, Bemporad, Axehill)
# for the bench's `daqp` feature: downloads the PyPI sdist daqp==0.11.0 with pip,
# checks its sha256 and extracts its csrc/ (include/, src/) and LICENSE into
# DEST (default: $CARGO_TARGET_DIR/daqp-0.11.0, or target/daqp-0.11.0).
#
#   sh bench/fetch_daqp.sh [DEST]
#   DAQP_SRC=DEST cargo bench -p mpc-bench --features daqp
#
# DAQP is not vendored into the repository.
set -eu

VERSION=0.11.0
SHA256=2f27baf18d2acca14186498e651b34e0bed455627e777d3fd8ba655e7e40f920
SDIST="daqp-$VERSION.tar.gz"
DEST=${1:-${CARGO_TARGET_DIR:-target}/daqp-$VERSION}

if [ -f "$DEST/include/api.h" ] && [ -f "$DEST/src/daqp.c" ]; then
    echo "DAQP $VERSION sources already in $DEST"
else
    TMP=$(mktemp -d)
    trap 'rm -rf "$TMP"' EXIT
    # --no-binary daqp, not :all:, so that the sdist's build requirements (setuptools,
    # wheel, cython), which pip installs to read its metadata, come as wheels instead of
    # being compiled from source (Cython alone takes minutes).
    pip download "daqp==$VERSION" --no-binary daqp --no-deps --dest "$TMP" >&2
    [ -f "$TMP/$SDIST" ] || { echo "fetch_daqp.sh: pip did not produce $SDIST" >&2; exit 1; }
    GOT=$(sha256sum "$TMP/$SDIST" | cut -d' ' -f1)
    if [ "$GOT" != "$SHA256" ]; then
        echo "fetch_daqp.sh: sha256 of $SDIST is $GOT, expected $SHA256" >&2
        exit 1
    fi
    tar -xzf "$TMP/$SDIST" -C "$TMP"
    mkdir -p "$DEST"
    rm -rf "$DEST/include" "$DEST/src"
    cp -R "$TMP/daqp-$VERSION/csrc/include" "$TMP/daqp-$VERSION/csrc/src" "$DEST/"
    cp "$TMP/daqp-$VERSION/LICENSE" "$DEST/LICENSE"
    echo "DAQP $VERSION sources extracted into $DEST"
fi
echo "export DAQP_SRC=$(cd "$DEST" && pwd)"
