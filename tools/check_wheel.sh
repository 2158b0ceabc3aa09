#!/usr/bin/env bash
# Builds robustiol's binary wheel and proves that it installs and runs without a Rust toolchain.
#
#   tools/check_wheel.sh [WORKDIR]
#
# 1. `maturin build --profile dist --zig --compatibility manylinux_2_28`: one abi3 wheel (every
#    CPython >= 3.11) linked by Zig against glibc 2.28, so it installs on common Linux
#    distributions (RHEL/Alma 8, Debian 10+, Ubuntu 18.10+).
# 2. `auditwheel show` prints the platform tag the wheel's symbols allow; the script fails unless
#    that is manylinux_2_28 or older.
# 3. A fresh virtual environment whose PATH has no cargo or rustc (checked) installs the wheel
#    (its Python dependencies come from PyPI) and runs `python -m robustiol reproduce --samples
#    2000` from outside the source tree.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
work="${1:-$(mktemp -d)}"
mkdir -p "$work"
work="$(cd "$work" && pwd)"
python -m pip install -q 'maturin>=1.5,<2' 'ziglang>=0.13' 'auditwheel>=6'
(cd "$root" && CARGO_TARGET_DIR="$work/target" maturin build --profile dist --zig --compatibility manylinux_2_28 \
    -o "$work/dist")
wheel="$(ls "$work"/dist/robustiol-*-abi3-*.whl)"
echo "wheel: $(basename "$wheel")"
python -m auditwheel show "$wheel" | tee "$work/auditwheel.txt"
grep -Eq 'manylinux_2_(1[0-9]|2[0-8])|manylinux(1|2010|2014)' "$work/auditwheel.txt" \
    || { echo "the wheel is not manylinux_2_28-compatible" >&2; exit 1; }
python -m venv "$work/venv"
clean_path="$work/venv/bin:/usr/local/bin:/usr/bin:/bin"
if PATH="$clean_path" command -v cargo >/dev/null || PATH="$clean_path" command -v rustc >/dev/null; then
    echo "cargo or rustc is on the clean PATH: the check would not prove anything" >&2
    exit 1
fi
env -i HOME="$HOME" PATH="$clean_path" python -m pip install -q "$wheel"
cd "$work"
env -i HOME="$HOME" PATH="$clean_path" python -c "import robustiol, sys; print('robustiol', robustiol.__version__, 'from', robustiol.__file__)"
env -i HOME="$HOME" PATH="$clean_path" python -m robustiol reproduce --samples 2000 --out "$work/report"
echo "ok: $(basename "$wheel") installs and runs without cargo or rustc"
