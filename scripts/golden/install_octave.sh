#!/usr/bin/env bash
# Installs GNU Octave and its image package (Debian packages), needed to
# regenerate crates/beadtrack-vision/tests/golden/octave/ with
#     octave --no-gui --quiet scripts/golden/octave_golden.m
# The committed golden data was made with Octave 7.3.0 and image 2.14.0
# (Debian bookworm).  Needs root; takes a few minutes.
set -euo pipefail
export DEBIAN_FRONTEND=noninteractive
apt-get update
apt-get install -y octave octave-image
octave --version | head -n 1
