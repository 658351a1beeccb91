#!/usr/bin/env bash
# Build the documentation site (MkDocs + Material) with warnings as errors.
#
#   bash scripts/build_docs.sh            # venv .docs-venv (created on first use), site in site/
#   DOCS_VENV=/tmp/dv SITE_DIR=/tmp/site bash scripts/build_docs.sh
#
# The build executes the env pages' table generators, renders the animated GIF
# (docs/hooks.py) and runs the tutorials' code (markdown-exec), so the venv holds the
# package with its train extra (torch, SB3) as well as the docs tools.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${DOCS_VENV:-.docs-venv}
SITE=${SITE_DIR:-site}
if [ ! -x "$VENV/bin/python" ]; then
    python3 -m venv "$VENV"
fi
PY="$VENV/bin/python"
# torch first: 2.13.0 is on the CI machine's disk, any other version downloads GBs
"$PY" -m pip install -q torch==2.13.0
"$PY" -m pip install -q -e ".[train]" "mkdocs>=1.6,<2" "mkdocs-material>=9.5" \
    "mkdocstrings[python]>=0.26" "markdown-exec[ansi]>=1.9" "pillow>=10"
# the tutorials' bash blocks run `python ...`: the venv's
export PATH="$(cd "$VENV" && pwd)/bin:$PATH"
export NUMBA_NUM_THREADS=${NUMBA_NUM_THREADS:-1}
export NO_MKDOCS_2_WARNING=1  # Material's banner about its successor
"$PY" -m mkdocs build --strict --clean --site-dir "$SITE"
echo "site written to $SITE/"
