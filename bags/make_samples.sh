#!/usr/bin/env bash
# Regenerate the sample bags bags/table3, bags/sweep and bags/palpation (fixed seeds: identical arrays
# every time). The arguments are SAMPLE_BAGS in contwrench_ros/commands/synth.py.
# Usage: bags/make_samples.sh [OUTPUT_DIR]   (default: the directory of this script)
# Needs a Python with contwrench_ros importable (e.g. `. install/setup.bash`, or
# PYTHONPATH=<repo>); PYTHON selects the interpreter (default python3).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
out="${1:-$here}"
mkdir -p -- "$out"
if ! "${PYTHON:-python3}" -c 'import contwrench_ros' 2>/dev/null; then
  export PYTHONPATH="$(dirname "$here")${PYTHONPATH:+:$PYTHONPATH}"
fi
exec "${PYTHON:-python3}" -c '
import sys
from contwrench_ros.commands.synth import make_sample_bags
for path in make_sample_bags(sys.argv[1]):
    print(path)
' "$out"
