#!/usr/bin/env bash
# Refresh constraints.txt: install the newest versions pyproject.toml allows into a fresh virtual
# environment, run the README's test command there (cargo test and pytest), and only if it
# passes write the environment's versions to constraints.txt (robustiol itself left out).
#
#   tools/lock.sh [WORKDIR]      (default: a temporary directory, removed afterwards)
#
# Takes as long as the test command (about a quarter of an hour on 2 cores). Commit the new
# constraints.txt together with whatever change made the suite pass with the new versions.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
work="${1:-$(mktemp -d)}"
[ $# -ge 1 ] || trap 'rm -rf "$work"' EXIT
python -m venv "$work/venv"
py="$work/venv/bin/python"
cd "$root"
"$py" -m pip install --upgrade '.[test]'
PATH="$work/venv/bin:$PATH" cargo test -p robustiol-core
PATH="$work/venv/bin:$PATH" "$py" -m pytest
{
  echo "# The versions the test command last passed with on a fresh clone (Linux x86-64, CPython 3.11):"
  echo "# pip install -c constraints.txt '.[test]' installs exactly these. Regenerate with tools/lock.sh,"
  echo "# which installs the latest versions pyproject.toml allows into a fresh venv, runs the test"
  echo "# command, and writes this file only if it passed."
  "$py" -m pip freeze --exclude-editable | grep -iv '^robustiol[ =@]' | LC_ALL=C sort -f
} > "$root/constraints.txt.new"
mv "$root/constraints.txt.new" "$root/constraints.txt"
echo "constraints.txt: $(grep -vc '^#' "$root/constraints.txt") pins from a passing run ($("$py" --version))"
