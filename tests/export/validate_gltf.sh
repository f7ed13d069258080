#!/usr/bin/env bash
# tests/export/validate_gltf.sh — the Khronos glTF validator (npm package gltf-validator)
# on .glb files.
#
#   tests/export/validate_gltf.sh FILE.glb...
#
# Installs the validator once into build/npm (or $GLTF_VALIDATOR_CACHE) with npm, prints
# each file's summary (errors, warnings, infos, hints) and every error and warning.
# Exits 1 when a file has an error (or cannot be read), 0 otherwise; exits 0 with
# "skipped: ..." when node/npm are missing or the registry cannot be reached, so a
# machine without them does not fail.
set -uo pipefail
cd "$(dirname "$0")/../.."

if [ $# -eq 0 ]; then
  echo "usage: $0 FILE.glb..." >&2
  exit 2
fi
version=2.0.0-dev.3.10
cache=${GLTF_VALIDATOR_CACHE:-build/npm}

if ! command -v node > /dev/null || ! command -v npm > /dev/null; then
  echo "validate_gltf: skipped: node or npm is not installed (apt-get install -y nodejs npm)"
  exit 0
fi
if [ ! -f "$cache/node_modules/gltf-validator/package.json" ]; then
  mkdir -p "$cache"
  if ! timeout 300 npm install --prefix "$cache" --no-audit --no-fund --no-save --loglevel=error "gltf-validator@$version" > "$cache/install.log" 2>&1; then
    echo "validate_gltf: skipped: npm could not install gltf-validator@$version (registry unreachable?):"
    tail -5 "$cache/install.log" | sed 's/^/  /'
    exit 0
  fi
fi

NODE_PATH="$cache/node_modules" node - "$@" << 'JS'
const fs = require('fs');
const validator = require('gltf-validator');
const files = process.argv.slice(2);
(async () => {
  let bad = 0;
  for (const file of files) {
    let bytes;
    try {
      bytes = new Uint8Array(fs.readFileSync(file));
    } catch (e) {
      console.log(`validate_gltf: ${file}: cannot read: ${e.message}`);
      bad++;
      continue;
    }
    const report = await validator.validateBytes(bytes, {uri: file, maxIssues: 100});
    const i = report.issues;
    console.log(`validate_gltf: ${file}: gltf-validator ${report.validatorVersion}: ${i.numErrors} errors, ${i.numWarnings} warnings, ` +
                `${i.numInfos} infos, ${i.numHints} hints`);
    for (const m of i.messages)
      if (m.severity <= 1) console.log(`  ${m.severity === 0 ? 'error' : 'warning'} ${m.code} ${m.pointer || ''}: ${m.message}`);
    if (i.numErrors > 0) bad++;
  }
  process.exit(bad ? 1 : 0);
})().catch((e) => {
  console.log(`validate_gltf: the validator failed: ${e}`);
  process.exit(1);
});
JS
