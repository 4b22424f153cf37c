#!/usr/bin/env bash
# The project's one test command (README, .ci/run): installs what the tests need when it is
# missing, then runs rustfmt, clippy, rustdoc (warnings denied: broken links fail) and every test of
# the workspace.
#
# - System packages: mesa-vulkan-drivers + libvulkan1 (the software Vulkan adapter, lavapipe, for
#   GPU tests), xvfb + xauth (a virtual X server for viewer tests), fonts-dejavu-core (the
#   TrueType font `btf chart` draws its text with), chromium-headless-shell (the browser that loads
#   `btf demo`'s report.html in a test: about 60 MB to download, 220 MB installed), python3-venv
#   when Python lacks venv.
#   Installed with apt-get when missing (as root, or through sudo).
# - Python packages for cross-checks (safetensors, numpy, btf-extractor) in a private virtual environment
#   under target/pyenv, created on first use.
# - GPU tests fail, never skip, without an adapter; BTF_SKIP_GPU=1 skips them on purpose. The
#   browser check of report.html fails without a browser; BTF_SKIP_BROWSER=1 skips it on purpose.
set -euo pipefail
cd "$(dirname "$0")/.."

need=()
for pkg in mesa-vulkan-drivers libvulkan1 xvfb xauth fonts-dejavu-core chromium-headless-shell; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need+=("$pkg")
done
python3 -c 'import venv, ensurepip' >/dev/null 2>&1 || need+=(python3-venv)
if ((${#need[@]})); then
  echo "test-all: installing ${need[*]}"
  sudo=""; [ "$(id -u)" = 0 ] || sudo="sudo"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${need[@]}"
fi

pyenv=target/pyenv
if [ ! -x "$pyenv/bin/python" ] || ! "$pyenv/bin/python" -c 'import safetensors, numpy, btf_extractor' >/dev/null 2>&1; then
  echo "test-all: creating $pyenv (safetensors, numpy, btf-extractor)"
  rm -rf "$pyenv"
  python3 -m venv "$pyenv"
  # btf-extractor 1.7.0 (the independent UBO2014/UBO2003 reader) builds a Cython extension
  # against the numpy 1 C API with old build tools, hence numpy<2, cython<3 and no build isolation.
  "$pyenv/bin/pip" install -q --disable-pip-version-check "numpy<2" "cython<3" poetry-core setuptools wheel "safetensors>=0.4"
  "$pyenv/bin/pip" install -q --disable-pip-version-check --no-build-isolation btf-extractor==1.7.0
fi
export BTF_PYTHON="$PWD/$pyenv/bin/python"

# A private runtime folder silences WSI warnings of the software Vulkan driver.
XDG_RUNTIME_DIR="$(mktemp -d)"
export XDG_RUNTIME_DIR
export CARGO_TERM_COLOR="${CARGO_TERM_COLOR:-never}"

cargo fmt --all --check
cargo clippy --workspace --all-targets --locked -- -D warnings
RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --locked
# The cargo-fuzz targets (not workspace members: fuzzing needs nightly) must at least compile.
cargo check --manifest-path fuzz/Cargo.toml --bins --locked --target-dir target/fuzz
cargo test --workspace --locked
