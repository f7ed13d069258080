#!/usr/bin/env bash
# tests/export/blender_render.sh — Debian's Blender imports a .glb and a .bvh written by
# smpl/export and renders one frame to PNG (tests/export/blender_render.py does the work).
#
#   tests/export/blender_render.sh MOTION.glb MOTION.bvh OUT.png [FRAME] [extra blender_render.py options]
#
# A benchmark-style check, not a test (a render takes tens of seconds on 2 cores). Exits 0
# with "skipped: ..." when blender is not installed (apt-get install -y blender).
set -uo pipefail
here=$(cd "$(dirname "$0")" && pwd)
if [ $# -lt 3 ]; then
  echo "usage: $0 MOTION.glb MOTION.bvh OUT.png [FRAME] [options]" >&2
  exit 2
fi
glb=$1 bvh=$2 out=$3 frame=${4:-0}
shift $(($# < 4 ? $# : 4))
if ! command -v blender > /dev/null; then
  echo "blender_render: skipped: blender is not installed (apt-get install -y blender)"
  exit 0
fi
log=$(mktemp)
blender -b --factory-startup -noaudio -P "$here/blender_render.py" -- --glb "$glb" --bvh "$bvh" --frame "$frame" --out "$out" "$@" > "$log" 2>&1
rc=$?
grep -E "^blender_render:|Error|Traceback" "$log"
if [ $rc -ne 0 ] || [ ! -s "$out" ]; then
  echo "blender_render: blender failed (status $rc); its log:"
  tail -30 "$log"
  rm -f "$log"
  exit 1
fi
rm -f "$log"
