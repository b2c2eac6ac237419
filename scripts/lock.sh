#!/usr/bin/env bash
# Refresh requirements.lock from pyproject.toml's ranges: every dependency, transitive ones
# included, pinned with its hashes. Then run `python3 -m pytest -q tests/test_golden.py`: a
# refresh that moves any figure shows up there, layer by layer, before it reaches a user.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m pip install -q pip-tools
python3 -m piptools compile -q --generate-hashes --allow-unsafe --strip-extras --extra dev --extra docs --extra ray \
  --no-emit-index-url --no-emit-find-links --upgrade -o requirements.lock pyproject.toml
