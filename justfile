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

# Criterion benchmarks (slow; not part of CI).
bench:
    cargo bench -p microfid-benches

# Everything CI runs, in order.
ci: fmt-check lint test doc nostd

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
