#!/usr/bin/env bash
# Enforces the unsafe policy (STYLE / issue 8): `unsafe` appears only in
# drivers/ and the transport (src/transport/ and the wire crate,
# crates/wire/), and every use (block, impl, fn) carries a
# `// SAFETY:` comment, on its own line or in the comment block right above
# it (or within the 3 lines above). Lists every use it finds; exits 1 on a
# violation. Comments that merely mention the word are not uses.
#
# Exempt: build output (target/) and the bindgen-generated V4L2 bindings
# (drivers/camera/v4l2-sys/src/bindings/), whose `unsafe extern` items are
# declarations of C functions, checked where they are called.
set -euo pipefail
cd "$(dirname "$0")/.."

files=$(git ls-files '*.rs'; git ls-files --others --exclude-standard '*.rs')
bad=0
count=0
for f in $(printf '%s\n' $files | sort -u); do
    [ -f "$f" ] || continue
    case "$f" in
        target/* | */target/* | drivers/camera/v4l2-sys/src/bindings/*) continue ;;
    esac
    # awk prints "line<TAB>status<TAB>code" for each use of `unsafe` in code.
    while IFS=$'\t' read -r line status code; do
        count=$((count + 1))
        where=ok
        case "$f" in
            drivers/* | src/transport/* | crates/wire/*) ;;
            *) where=outside ;;
        esac
        if [ "$where" = outside ]; then
            echo "FAIL $f:$line: unsafe outside drivers/, src/transport/ and crates/wire/: $code"
            bad=1
        elif [ "$status" != safety ]; then
            echo "FAIL $f:$line: unsafe without a // SAFETY: comment above it: $code"
            bad=1
        else
            echo "ok   $f:$line: $code"
        fi
    done < <(awk '
        {
            text = $0
            code = text
            sub(/\/\/.*/, "", code)          # drop line comments
            is_comment = (text ~ /^[ \t]*\/\//)
            has_safety = (text ~ /SAFETY:/)
            if (code ~ /(^|[^A-Za-z0-9_])unsafe([^A-Za-z0-9_]|$)/) {
                ok = has_safety
                # the 3 lines above
                for (k = 1; k <= 3; k++) if (safety[NR - k]) ok = 1
                # the comment block directly above
                if (block_safety) ok = 1
                gsub(/^[ \t]+/, "", code)
                printf "%d\t%s\t%s\n", NR, (ok ? "safety" : "missing"), code
            }
            safety[NR] = has_safety
            if (is_comment) {
                block_safety = block_safety || has_safety
            } else {
                block_safety = 0
            }
        }' "$f")
done

echo "$count uses of unsafe checked"
if [ "$bad" -ne 0 ]; then
    echo "unsafe policy violated (see FAIL lines)" >&2
    exit 1
fi
