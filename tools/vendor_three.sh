#!/bin/sh
# Re-vendor three.js for the 3D viewer (eetrack.export.viewer) from the npm registry.
#
# The classes of three.js the viewer uses (the list in entry.js below: add to it when the viewer's
# script needs another) and OrbitControls are bundled by esbuild into one minified classic script
# that defines the global THREE (THREE.OrbitControls included), so that the viewer page inlines it in
# a plain <script> and opens from file:// with no module loading and no request. The bundle, the
# licence of three.js and the version (VERSION) go to src/eetrack/export/viewer_assets/.
#
#   tools/vendor_three.sh            # the version pinned below
#   THREE_VERSION=0.189.0 tools/vendor_three.sh
#
# Needs node and npm (esbuild is only used here, not at run time).
set -eu
THREE_VERSION="${THREE_VERSION:-0.188.0}"
ESBUILD_VERSION="${ESBUILD_VERSION:-0.28.2}"
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
ASSETS="$ROOT/src/eetrack/export/viewer_assets"
WORK="$(mktemp -d)"
trap 'rm -rf "$WORK"' EXIT
cd "$WORK"
npm init -y >/dev/null
npm install --silent --no-audit --no-fund "three@$THREE_VERSION" "esbuild@$ESBUILD_VERSION"
cat > entry.js <<'JS'
export {
    AmbientLight, BufferGeometry, Color, CylinderGeometry, DirectionalLight, Float32BufferAttribute,
    GridHelper, Group, LineBasicMaterial, LineSegments, Mesh, MeshBasicMaterial,
    MeshLambertMaterial, PerspectiveCamera, Quaternion, Scene, SphereGeometry, Vector2, Vector3,
    WebGLRenderer,
} from "three";
export { OrbitControls } from "three/examples/jsm/controls/OrbitControls.js";
JS
npx esbuild entry.js --bundle --minify --format=iife --global-name=THREE --legal-comments=none \
    --target=es2020 --outfile=three.bundle.min.js
mkdir -p "$ASSETS"
{
    printf '/* three.js r%s (part of it) with OrbitControls, bundled ' \
        "$(echo "$THREE_VERSION" | cut -d. -f2)"
    printf 'by esbuild %s from the npm package three@%s (tools/vendor_three.sh). MIT licence. */\n' \
        "$ESBUILD_VERSION" "$THREE_VERSION"
    cat three.bundle.min.js
} > "$ASSETS/three.bundle.min.js"
cp node_modules/three/LICENSE "$ASSETS/LICENSE.three.txt"
printf 'three %s\nesbuild %s\n' "$THREE_VERSION" "$ESBUILD_VERSION" > "$ASSETS/VERSION.three.txt"
ls -l "$ASSETS"
