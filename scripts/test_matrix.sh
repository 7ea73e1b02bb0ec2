#!/usr/bin/env bash
# The test matrix: the full suite on Blender 5.0, the smoke subset (-m smoke) on the 4.2 and 4.5 LTS lines.
# One venv per Blender under $MATRIX_DIR (default .venv/matrix, ignored by git), created on first use;
# the full-suite one also gets the rest of requirements.txt.
#
#   bash scripts/test_matrix.sh              # all three
#   BLENDERS="4.2.23" bash scripts/test_matrix.sh
#
# Versions: the newest bpy wheels for Python 3.11 per line (`pip index versions bpy`).
set -uo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-python3.11}
MATRIX_DIR=${MATRIX_DIR:-.venv/matrix}
BLENDERS=${BLENDERS:-"4.2.23 4.5.15 5.0.1"}
FULL=${FULL:-5.0.1}            # the version that runs the whole suite
NUMPY=${NUMPY:-1.26.4}         # bpy 4.2 does not pin numpy and breaks with numpy 2
PYTEST=${PYTEST:-8.4.2}

# requirements.txt beyond bpy, numpy and pytest (e.g. matplotlib for the bench plots): the full-suite
# venv gets them too, reinstalled whenever that list changes.
extras() {
    sed -e 's/#.*//' -e 's/[[:space:]]*$//' requirements.txt | grep -v -E '^(bpy|numpy|pytest)([=<>!~ ]|$)' | grep -v '^$'
}

mkdir -p "$MATRIX_DIR"
failed=()
for version in $BLENDERS; do
    venv="$MATRIX_DIR/bpy-$version"
    if [ ! -f "$venv/.installed" ]; then
        echo "== creating $venv"
        rm -rf "$venv"
        "$PYTHON" -m venv "$venv" || { failed+=("$version (venv)"); continue; }
        "$venv/bin/python" -m pip install --quiet --upgrade pip
        if "$venv/bin/python" -m pip install --quiet "bpy==$version" "numpy==$NUMPY" "pytest==$PYTEST"; then
            touch "$venv/.installed"
        else
            failed+=("$version (install)")
            continue
        fi
    fi
    if [ "$version" = "$FULL" ]; then
        want=$(extras | sha1sum | cut -c1-12)
        if [ "$(cat "$venv/.extras" 2>/dev/null)" != "$want" ]; then
            mapfile -t pkgs < <(extras)
            echo "== $venv: installing ${pkgs[*]:-no extras}"
            if [ ${#pkgs[@]} -eq 0 ] || "$venv/bin/python" -m pip install --quiet "${pkgs[@]}"; then
                echo "$want" > "$venv/.extras"
            else
                failed+=("$version (extras)")
                continue
            fi
        fi
        echo "== bpy $version: full suite"
        args=(-q -p no:cacheprovider)
    else
        echo "== bpy $version: smoke subset"
        args=(-q -p no:cacheprovider -m smoke)
    fi
    case "$version" in
        4.2.*)
            # The bpy 4.2 module segfaults in interpreter shutdown once any PropertyGroup property with a
            # Python callback (get/set/update/poll) was registered, even after unregistering it (4.5 and 5.0
            # do not). Exit straight after pytest has reported, with its exit status.
            "$venv/bin/python" -c 'import os, sys, pytest; rc = pytest.main(sys.argv[1:]); sys.stdout.flush(); sys.stderr.flush(); os._exit(int(rc))' "${args[@]}" || failed+=("$version")
            ;;
        *)
            "$venv/bin/python" -m pytest "${args[@]}" || failed+=("$version")
            ;;
    esac
done

if [ ${#failed[@]} -ne 0 ]; then
    echo "test matrix FAILED on: ${failed[*]}"
    exit 1
fi
echo "test matrix passed: $BLENDERS"
