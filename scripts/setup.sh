#!/usr/bin/env bash
# Installs what building and running tiltfuse needs beyond the Rust toolchain, from package
# registries only (nothing is downloaded at build or run time afterwards):
#   - Debian packages: OpenCV (edge-node capture/detection, sim-net render), clang for the
#     OpenCV bindings, openssl for the mutual-TLS certificates (deploy/tls, tests/mtls.rs),
#     iproute2 for the network namespaces of tests/hosts.rs;
#   - the ONNX Runtime library, unpacked from the PyPI wheel onnxruntime==1.31.1 into
#     .cache/onnxruntime/ (Debian 12 has no package; `ort` loads it at run time);
#   - the Python Zenoh binding eclipse-zenoh==1.10.2 (the Rust zenoh's version) into
#     .cache/python/, for the test client that is not Rust (tests/python/track_client.py).
# Idempotent: a second run installs nothing. Prints `export ORT_DYLIB_PATH=...` and
# `export TILTFUSE_PYTHONPATH=...` at the end;
# scripts/test.sh and scripts/run-demo.sh source it themselves.
set -euo pipefail
cd "$(dirname "$0")/.."

APT_PACKAGES=(libopencv-dev clang libclang-dev openssl iproute2)
ORT_VERSION=1.31.1
ORT_DIR=.cache/onnxruntime
ORT_LIB="$ORT_DIR/libonnxruntime.so.$ORT_VERSION"

missing=()
for p in "${APT_PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
    echo "setup: installing ${missing[*]}" >&2
    SUDO=""
    [ "$(id -u)" -ne 0 ] && SUDO="sudo"
    $SUDO env DEBIAN_FRONTEND=noninteractive apt-get update -qq
    $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

if [ ! -f "$ORT_LIB" ]; then
    echo "setup: fetching the ONNX Runtime $ORT_VERSION library from its PyPI wheel" >&2
    mkdir -p "$ORT_DIR/wheel"
    python3 -m pip download --quiet --no-deps --only-binary=:all: \
        --dest "$ORT_DIR/wheel" "onnxruntime==$ORT_VERSION"
    python3 - "$ORT_DIR" "$ORT_VERSION" <<'PY'
import glob, sys, zipfile
out, version = sys.argv[1], sys.argv[2]
wheel = glob.glob(f"{out}/wheel/onnxruntime-{version}-*.whl")[0]
name = f"libonnxruntime.so.{version}"
with zipfile.ZipFile(wheel) as z:
    member = next(m for m in z.namelist() if m.endswith("/capi/" + name))
    with z.open(member) as src, open(f"{out}/{name}", "wb") as dst:
        dst.write(src.read())
PY
    rm -rf "$ORT_DIR/wheel"
fi
ZENOH_PY_VERSION=1.10.2
PY_DIR=.cache/python
if [ ! -f "$PY_DIR/eclipse_zenoh-$ZENOH_PY_VERSION.dist-info/METADATA" ]; then
    echo "setup: installing the Python package eclipse-zenoh==$ZENOH_PY_VERSION into $PY_DIR" >&2
    rm -rf "$PY_DIR"
    python3 -m pip install --quiet --disable-pip-version-check --root-user-action=ignore \
        --only-binary=:all: --target "$PY_DIR" "eclipse-zenoh==$ZENOH_PY_VERSION" >&2
fi
echo "export ORT_DYLIB_PATH=$(pwd)/$ORT_LIB"
echo "export TILTFUSE_PYTHONPATH=$(pwd)/$PY_DIR"
