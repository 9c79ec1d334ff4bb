#!/usr/bin/env bash
# Check that pyproject.toml's lower bounds work: in a new virtual environment, install every dependency of the
# package and of its test extra at exactly the version its '>=' names, then run the tests (all of them, or the
# pytest arguments given, e.g. `bash .ci/lower_bounds.sh tests/test_gym_api.py`).
#
# torch is the one exception: it is installed as torch==$LOWER_BOUNDS_TORCH (default 2.13.0, the CPU build this
# workplace and CI install), since the CPU builds of older releases are not on PyPI and a CUDA build is several
# GB. docs/ecosystem.md says which torch releases have been tried. Not a step of .ci/run: it takes as long as
# the suite itself.
set -euo pipefail
cd "$(dirname "$0")/.."
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
python3 -m venv "$scratch/venv"
# shellcheck disable=SC1091
source "$scratch/venv/bin/activate"
python -m pip install -q "torch==${LOWER_BOUNDS_TORCH:-2.13.0}"
python - > "$scratch/lower.txt" <<'EOF'
import re
import tomllib

with open("pyproject.toml", "rb") as f:
    project = tomllib.load(f)["project"]
for requirement in project["dependencies"] + project["optional-dependencies"]["test"]:
    bound = re.fullmatch(r"\s*([A-Za-z0-9_.-]+)\s*>=\s*([^,;\s]+)\s*(;.*)?", requirement)
    if bound and bound.group(1).lower() != "torch":
        print(f"{bound.group(1)}=={bound.group(2)}")
EOF
echo "+ constraints (pyproject.toml's lower bounds):"
cat "$scratch/lower.txt"
if ! python -m pip install -c "$scratch/lower.txt" -e '.[test]' > "$scratch/pip.log" 2>&1; then
    tail -n 30 "$scratch/pip.log" >&2  # pip's account of the conflict
    exit 1
fi
python -m pip list --format=freeze
status=0
python -m pytest -q "$@" || status=$?
if [ "$status" -eq 5 ]; then
    echo ".ci/lower_bounds.sh: pytest collected no tests (exit 5)" >&2
    exit 1
fi
exit "$status"
