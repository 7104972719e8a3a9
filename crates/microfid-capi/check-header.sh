#!/usr/bin/env bash
# Checks that include/microfid.h is what cbindgen generates from src/lib.rs now.
# Usage: crates/microfid-capi/check-header.sh [--update]
set -euo pipefail
cd "$(dirname "$0")"
if ! command -v cbindgen >/dev/null 2>&1; then
    echo "check-header: cbindgen is not installed (cargo install cbindgen --locked)" >&2
    exit 2
fi
tmp=$(mktemp)
trap 'rm -f "$tmp"' EXIT
cbindgen --quiet --config cbindgen.toml --crate microfid-capi --output "$tmp"
if [[ "${1:-}" == "--update" ]]; then
    cp "$tmp" include/microfid.h
    echo "check-header: include/microfid.h regenerated"
elif ! diff -u include/microfid.h "$tmp"; then
    echo "check-header: include/microfid.h is out of date; run crates/microfid-capi/check-header.sh --update" >&2
    exit 1
else
    echo "check-header: include/microfid.h is current"
fi
