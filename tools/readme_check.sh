#!/usr/bin/env bash
# Runs every command of the README's "Usage" section, in order, from the repository root, the
# way a new user would after its install line. The install line itself
# (`cargo install --path crates/microfid-cli`) is replaced by a release build of the same
# binary put first on PATH, so the check leaves ~/.cargo/bin alone. Outputs go to out/ (ignored
# by git), which is emptied first. Fails at the first command that fails.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked -p microfid-cli
export PATH="$PWD/target/release:$PATH"
rm -rf out
mkdir -p out
# The ```sh blocks between "## Usage" and the next "## " heading.
commands=$(awk '
    /^## / { in_usage = ($0 == "## Usage") ; next }
    in_usage && /^```sh$/ { in_block = 1; next }
    in_usage && /^```$/ { in_block = 0; next }
    in_usage && in_block && NF { print }
' README.md)
if [ -z "$commands" ]; then
    echo "readme_check: no commands found in the README's Usage section" >&2
    exit 1
fi
n=0
while IFS= read -r line; do
    case "$line" in
        "cargo install "*) echo "readme: (install) $line: using target/release/microfid"; continue ;;
    esac
    n=$((n + 1))
    echo "readme: \$ $line"
    bash -euo pipefail -c "$line" </dev/null
done <<< "$commands"
echo "readme: all $n commands of the Usage section ran"
