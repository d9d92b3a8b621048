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
exit $fail
