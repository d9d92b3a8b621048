#!/usr/bin/env bash
# The dependency arrows of docs/ARCHITECTURE.md, checked on the includes (CMake target
# visibility enforces the same at build time).
set -euo pipefail
cd "$(dirname "$0")/.."
fail=0
check() {  # folder, forbidden include paths (regex, from the start), folder to leave out
  local hits
  hits=$(grep -rnE "#include *[<\"]$2" "$1" --include='*.cpp' --include='*.hpp' \
    ${3:+--exclude-dir="$3"} || true)
  if [ -n "$hits" ]; then
    echo "layering: $1 must not include $2:"
    echo "$hits"
    fail=1
  fi
}
check protocol '(hal|sim|host|fwsim|tools|app)/'
check hal '(sim|host|fwsim|tools|app)/'
check firmware-sim '(host|tools|app)/'
check sim '(host|fwsim|tools|app)/'
# host/'s libraries see hal/'s interfaces only; host/app (the composition root) names backends.
check host '(sim|fwsim|tools|app)/' app
check host 'hal/(dxl_bus|dxl_arm|serial_port|uvc_camera|expected)\.hpp' app
# Inside host/: the loop sees none of the libraries built on it; the kinematics see no loop.
check host/loop 'host/(kin/|act/|teleop\.hpp|kin_solver|episode_|lcm_telemetry)'
check host/kin '(hal/|host/(loop|controllers|act/|teleop|episode_|lcm_|kin_solver))'
check host/record 'host/(kin/|act/|teleop|kin_solver|lcm_telemetry)'
check host/act_core 'host/act/(policy|policy_controller|train|inspect)\.hpp'
# The HAL's backends do not lean on the maintenance library above them.
check hal/src 'hal/servo_maintenance'
check hal/maintenance '(app|tools)/'
# Sessions assemble; front ends run them: the session library names no front end.
check host/app/session 'app/(scripted_episode|teleop_sessions|replay|dataset|rerender|stage_table|gaze|folder_lock|eval|sweep|bringup|stage_bench|episode_media|sim_render|uvc_cameras|act_controller|browser/)'
# Bring-up stands on the bus alone: no session, no simulation.
check host/app/bringup '(app/(session|backend|run_config)|sim/)'
# The Parquet library is a format, nothing of the robot.
check host/parquet '(hal|host|sim|app|protocol|fwsim)/'
exit $fail
