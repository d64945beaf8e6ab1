#!/usr/bin/env bash
# The main job: the whole study end to end on the simulated rig (acq demo), into demo-out/.
# Extra arguments go to acq demo, e.g. `bash scripts/demo.sh --quick` or `--out DIR`.
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
args=("$@")
case " ${args[*]-} " in
    *" --out "*|*" -o "*) ;;
    *) args+=(--out demo-out) ;;
esac
acq demo "${args[@]}"
