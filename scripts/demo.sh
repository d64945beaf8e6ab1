#!/usr/bin/env bash
# The main job: simulate one short session on the simulated rig and inspect it.
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
out="${1:-demo-out}"
if [ ! -f "$out/sessions/C_M1_T1_01.mcap" ]; then
    acq simulate --preset one --clip-seconds 10 --size 320x180 --out "$out/sessions"
fi
acq inspect "$out/sessions/C_M1_T1_01.mcap" --plot "$out/C_M1_T1_01.png"
