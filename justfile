# microfid task runner. `.ci/run` runs `just ci`; every recipe is a plain cargo command.

# Run the whole test suite (the README's test command).
default: test

# Format every crate in place.
fmt:
    cargo fmt --all

# Check formatting without changing files (CI).
fmt-check:
    cargo fmt --all -- --check

# Clippy over every crate and target; warnings are errors.
lint:
    cargo clippy --workspace --all-targets -- -D warnings

# The whole test suite: unit, property, parity, golden and CLI tests.
test:
    cargo test --workspace

# API docs; broken links and missing docs are errors.
doc:
    RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps

# The codec builds `no_std` for a bare-metal target (skipped, with a notice, where the
# toolchain cannot add the target).
nostd:
    #!/usr/bin/env bash
    set -euo pipefail
    target=thumbv7em-none-eabihf
    if ! rustup target list --installed 2>/dev/null | grep -qx "$target"; then
        rustup target add "$target" >/dev/null 2>&1 || true
    fi
    if rustup target list --installed 2>/dev/null | grep -qx "$target"; then
        cargo build -p microfid-codec --no-default-features --target "$target"
    else
        echo "nostd: SKIPPED: the toolchain cannot add $target on this machine"
    fi

# The C API end to end: build the library, check the cbindgen header is current, compile the
# C examples with -Wall -Werror, run them under valgrind (no errors, no leaks) and compare their
# output with the CLI's on the same frames (`detect --json`, `displacement --json`).
capi-test:
    #!/usr/bin/env bash
    set -euo pipefail
    target=$(cargo metadata --format-version 1 --no-deps | sed -n 's/.*"target_directory":"\([^"]*\)".*/\1/p')
    out="$target/capi-test"
    mkdir -p "$out"
    # One cargo invocation, so that the library, the CLI and the comparison tool share one
    # feature resolution (and one build of the workspace's crates).
    cargo build -p microfid-capi -p microfid-cli --lib --bins --example json_match
    crates/microfid-capi/check-header.sh
    lib="$target/debug/libmicrofid_capi.a"
    for prog in detect camera_loop; do
        cc -std=c11 -O1 -g -Wall -Wextra -Werror -Icrates/microfid-capi/include \
            "crates/microfid-capi/examples/c/$prog.c" "$lib" -lpthread -ldl -lm -o "$out/$prog"
    done
    # Leaks of any kind but "still reachable" and any memory error fail; the only suppression
    # is rayon's never-joined pool threads (see the file).
    vg="valgrind --quiet --error-exitcode=1 --leak-check=full --errors-for-leak-kinds=definite,possible --suppressions=crates/microfid-capi/valgrind.supp"
    frame=testdata/frames/nanopositioner.png
    echo "capi-test: detect.c under valgrind on $frame"
    $vg "$out/detect" "$frame" > "$out/detect.c.jsonl"
    "$target/debug/microfid" detect --json "$frame" > "$out/detect.cli.jsonl"
    "$target/debug/examples/json_match" --ignore elapsed_ms "$out/detect.cli.jsonl" "$out/detect.c.jsonl"
    echo "capi-test: camera_loop.c under valgrind on a rendered nanopositioner sequence (12-bit camera)"
    rm -rf "$out/seq"
    "$target/debug/microfid" synth --preset nanopositioner --frames 4 --amplitude 5um --noise 2 --output-dir "$out/seq" > /dev/null
    $vg "$out/camera_loop" 2 5 20 244.29 "$out"/seq/frame*.png > "$out/camera.c.jsonl"
    "$target/debug/microfid" displacement --json --single-thread --reference 2,5 --reference-distance 244.29um --moving 20 "$out"/seq/frame*.png \
        | grep -v '"summary"' > "$out/camera.cli.jsonl"
    "$target/debug/examples/json_match" --subset --ignore timestamp_s --tol 1e-9 "$out/camera.c.jsonl" "$out/camera.cli.jsonl"
    echo "capi-test: ok"

# Python bindings (python/, its own cargo workspace): build and install them from source into
# a fresh venv (`pip install ./python`, maturin comes from pyproject's build-system), then run
# the pytest suite, which compares against the Rust library and the CLI. Venv in
# target/python-venv (or $MICROFID_PY_VENV).
python-test:
    #!/usr/bin/env bash
    set -euo pipefail
    venv="${MICROFID_PY_VENV:-$PWD/target/python-venv}"
    rm -rf "$venv"
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet --disable-pip-version-check ./python pytest numpy
    # The Rust programs the tests compare against: the dev build of `just test` (a no-op
    # after it), used in place rather than through `cargo run` (which may resolve features
    # differently and rebuild).
    cargo test --workspace --no-run --quiet
    target="$(cargo metadata --no-deps --format-version 1 | python3 -c 'import json, sys; print(json.load(sys.stdin)["target_directory"])')"
    export MICROFID_CLI="$target/debug/microfid" MICROFID_DETECT_JSON="$target/debug/examples/detect_json"
    cd python && "$venv/bin/python" -m pytest -q -p no:cacheprovider tests

# Formatting and clippy of the Python bindings' Rust code (warnings are errors).
python-lint:
    cd python && cargo fmt --all -- --check
    cd python && cargo clippy --workspace --all-targets -- -D warnings

# The Python example: a displacement series on rendered frames, plotted (needs matplotlib in
# the venv of `just python-test`).
python-example:
    "${MICROFID_PY_VENV:-$PWD/target/python-venv}/bin/pip" install --quiet matplotlib
    "${MICROFID_PY_VENV:-$PWD/target/python-venv}/bin/python" python/examples/displacement_plot.py --frames 20 --output out/displacement.png

# Criterion benchmarks (slow; not part of CI).
bench:
    cargo bench -p microfid-benches

# Everything CI runs, in order.
# Every command of the README's Usage section, run as written from the repository root.
readme:
    tools/readme_check.sh

ci: fmt-check lint test doc nostd capi-test python-test readme

# Fuzz every target for SECONDS each (cargo-fuzz, libFuzzer; see docs/reliability.md). On a
# stable toolchain RUSTC_BOOTSTRAP=1 lets cargo-fuzz use the nightly-only sanitizer flags.
fuzz SECONDS="60":
    #!/usr/bin/env bash
    set -euo pipefail
    cd fuzz
    for t in detect_image frame_stream json_readers codec units; do
        # New inputs go to a scratch corpus (ignored by git); the committed seeds are read only.
        mkdir -p scratch/$t
        RUSTC_BOOTSTRAP=1 cargo fuzz run $t scratch/$t corpus/$t -- \
            -max_total_time={{SECONDS}} -rss_limit_mb=2048 -max_len=65536
    done
