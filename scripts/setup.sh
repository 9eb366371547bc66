#!/usr/bin/env bash
# Set up lct_ff on a fresh machine (Python 3.11, pip, gcc, Node.js 20 + npm): a virtual
# environment in .venv with pinned ROS 2 Jazzy from PyPI and every run/test dependency, then a
# normal (non-editable) install of the package so that data_files (config, launch, package.xml)
# land in share/lct_ff (plus lib/lct_ff/<node> links and .venv/setup.sh for `ros2 run` and
# `ros2 launch`: scripts/ament_links.py), then Foxglove's npm packages for the tests (test/node,
# `npm ci`).
# Re-running is fast: the pinned requirements are only re-installed when requirements.txt changes.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${LCT_FF_VENV:-$ROOT/.venv}"
PYTHON="${PYTHON:-$(command -v python3.11 || command -v python3)}"

# Debian packages: iproute2 (ip) and tcpdump for the two-host test in network namespaces
# (test/test_two_hosts.py). Installed when missing and this runs as root (CI on a fresh Debian
# machine); otherwise that test skips and says why.
missing=()
command -v ip >/dev/null 2>&1 || missing+=(iproute2)
command -v tcpdump >/dev/null 2>&1 || missing+=(tcpdump)
if [ "${#missing[@]}" -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "[setup] installing Debian packages: ${missing[*]}"
    DEBIAN_FRONTEND=noninteractive apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"
  else
    echo "[setup] note: ${missing[*]} missing (needs root and apt-get); the two-host test skips"
  fi
fi

if [ ! -x "$VENV/bin/python" ]; then
  echo "[setup] creating virtual environment $VENV with $PYTHON"
  "$PYTHON" -m venv "$VENV"
fi
PIP=("$VENV/bin/python" -m pip --disable-pip-version-check)
stamp="$VENV/.lct_ff-requirements.sha256"
want="$(sha256sum "$ROOT/requirements.txt" | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  echo "[setup] installing pinned requirements (requirements.txt)"
  "${PIP[@]}" install -q -r "$ROOT/requirements.txt"
  echo "$want" > "$stamp"
else
  echo "[setup] pinned requirements already installed"
fi
echo "[setup] installing lct_ff from $ROOT"
# A normal install from a copy of the tree, so build/ and *.egg-info never litter the checkout.
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
tar -C "$ROOT" --exclude=./.venv --exclude=./.git --exclude=./log --exclude=./build \
    --exclude=./install --exclude=./test/node/node_modules --exclude='*.egg-info' \
    --exclude=__pycache__ -cf - . | tar -C "$tmp" -xf -
"${PIP[@]}" install -q --no-deps --no-build-isolation --force-reinstall "$tmp"
# the ament layout `ros2 run lct_ff <node>` and `ros2 launch lct_ff ...` read: pip puts the node
# scripts in .venv/bin, the ROS 2 tools look in .venv/lib/lct_ff (links made here; package.xml,
# config and launch are in .venv/share/lct_ff from setup.py's data_files)
"$VENV/bin/python" "$ROOT/scripts/ament_links.py" "$VENV"
# an environment hook like colcon's install/setup.sh: the ROS 2 tools find lct_ff in the venv
cat > "$VENV/setup.sh" <<EOF
# source me (any POSIX shell): \`ros2 run lct_ff <node>\` and \`ros2 launch lct_ff
# bench.launch.py\` then find the lct_ff installed in $VENV
case ":\${AMENT_PREFIX_PATH:-}:" in
  *":$VENV:"*) ;;
  *) export AMENT_PREFIX_PATH="$VENV\${AMENT_PREFIX_PATH:+:\$AMENT_PREFIX_PATH}" ;;
esac
EOF
# Byte-code for the checkout too: tests, benchmarks and studies import lct_ff from here
# (PYTHONPATH=checkout), and where PYTHONDONTWRITEBYTECODE is set every such process would
# compile each module it imports again (compileall writes whatever that variable says; a
# stale .pyc is recompiled in memory, so an edited file is never run from old byte-code)
"$VENV/bin/python" -m compileall -q -j 0 "$ROOT/lct_ff" "$ROOT/scripts" >/dev/null
# Foxglove's own JavaScript readers for the Foxglove tests (test/node, pinned by package-lock.json)
NODE_DIR="$ROOT/test/node"
if command -v npm >/dev/null 2>&1; then
  lock="$(sha256sum "$NODE_DIR/package-lock.json" | cut -d' ' -f1)"
  if [ ! -f "$NODE_DIR/node_modules/.lct_ff-lock.sha256" ] \
      || [ "$(cat "$NODE_DIR/node_modules/.lct_ff-lock.sha256")" != "$lock" ]; then
    echo "[setup] installing the pinned npm packages of test/node (npm ci)"
    (cd "$NODE_DIR" && npm ci --no-audit --no-fund --loglevel=error)
    echo "$lock" > "$NODE_DIR/node_modules/.lct_ff-lock.sha256"
  else
    echo "[setup] npm packages of test/node already installed"
  fi
else
  echo "[setup] warning: npm not found; test/test_foxglove.py needs Node.js 20 and npm" >&2
fi
echo "[setup] done: $VENV/bin/lct-ff (ROS 2 tools: . $VENV/setup.sh, then ros2 run lct_ff <node>)"
