#!/usr/bin/env bash
# Regenerates the tables SITL flights fly with, each measured on the component that uses it:
#   sitl/contracts/vo-sitl.json  the OpenCV VO at the SITL camera's resolution and tuning
#                                (rendered survey flights, every setting, 3 replays; ε aligned)
#   sitl/contracts/lidar-arena.json  kiss-icp on the SITL drone's LiDAR in its arena (ten
#                                arena flights at the missions' speeds, 3 replays)
#   sitl/models/emulator.json    the emulated vehicle's response and W, identified from a
#                                calibration flight of the built-in mission on the autopilot's
#                                position, under the default disturbances
#   sitl/models/px4-sih.json     the same for the real PX4 (SITL with SIH, motion capture)
#   sitl/models/emulator-sih.json  the same for the emulator's sih airframe (PX4 SIH's quadrotor)
#   sitl/models/*-fbl.json       each of those vehicles' response through the thrust-attitude law
#                                (fbl-rmpc's attitude setpoints; identified after the models above,
#                                whose drag the law compensates)
# (the dead time searched up to identify's default, 0.15 s: the PX4-like vehicles' is about
# two control periods, which the controller predicts over)
# About 11 minutes on 2 cores. Usage: bash scripts/sitl_tables.sh [--models]  (--models: the
# vehicle models alone, about 8 minutes)
set -euo pipefail
cd "$(dirname "$0")/.."
if [[ "${1:-}" != "--models" ]]; then
  ./lf profile rendered --camera sitl --aligned --repeat 3 -o sitl/contracts/vo-sitl.json
  ./lf profile rendered --estimator lidar --knobs v1/p3/r20,v0.75/p3/r20,v0.5/p3/r20,v0.3/p2/r20 --repeat 3 \
    -o sitl/contracts/lidar-arena.json
fi
./lf sitl groundstation/missions/reach-avoid-2.yaml --estimator autopilot --calibration --out out/calibration
./lf identify out/calibration -o sitl/models/emulator.json --plot out/calibration/fit.png
./lf sitl groundstation/missions/reach-avoid-2.yaml --autopilot px4 --estimator autopilot --calibration \
  --out out/calibration-px4
./lf identify out/calibration-px4 -o sitl/models/px4-sih.json --plot out/calibration-px4/fit.png
./lf sitl groundstation/missions/reach-avoid-2.yaml --airframe sih --estimator autopilot --calibration \
  --out out/calibration-sih
./lf identify out/calibration-sih -o sitl/models/emulator-sih.json --plot out/calibration-sih/fit.png
for target in "emulator:--autopilot emulator:emulator-fbl" "px4:--autopilot px4:px4-sih-fbl" \
              "sih:--airframe sih:emulator-sih-fbl"; do
  IFS=: read -r name option model <<<"$target"
  read -r -a args <<<"$option"
  ./lf sitl groundstation/missions/reach-avoid-2.yaml "${args[@]}" --estimator autopilot --calibration \
    --controller fbl-rmpc --out "out/calibration-$name-fbl"
  ./lf identify "out/calibration-$name-fbl" -o "sitl/models/$model.json" --plot "out/calibration-$name-fbl/fit.png"
done
