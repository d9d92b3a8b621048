#!/usr/bin/env bash
# The dependency arrows of docs/ARCHITECTURE.md, checked on the includes (CMake target
# visibility enforces the same at build time).
set -euo pipefail
cd "$(dirname "$0")/.."
fail=0
check() {  # folder, forbidden include prefixes (regex)
  local hits
  hits=$(grep -rnE "#include *[<\"]($2)/" "$1" --include='*.cpp' --include='*.hpp' || true)
  if [ -n "$hits" ]; then
    echo "layering: $1 must not include $2:"
    echo "$hits"
    fail=1
  fi
}
check protocol 'hal|sim|host|fwsim|tools'
check hal 'sim|host|fwsim|tools'
check firmware-sim 'host|tools'
check sim 'host|fwsim|tools'
[ -d host ] && check host 'sim|fwsim|tools'
exit $fail
