#!/usr/bin/env bash
# warp-lang for the GPU machine in two device commands. Its wheel (144 MB) is more than one command
# carries (64 MiB), so this installs it here, packs the package without what a GPU does not load (the
# CPU-only clang library, tests, examples) as xz with a 256 MiB dictionary (64 MB for 1.20.1), and
# splits that into DIR/w1 (14 MB: carry it with .whl) and DIR/w2 (the rest and the sha256: carry it
# with the measuring command). DIR should be ignored by git (e.g. `carried`, in .git/info/exclude).
# On the machine: cp both parts' wpart.* into one folder, `cat` them (in order) into FILE, check
# the sha256, and run `WARP_TAR=FILE experiments/warp_gpu.sh OUT SECONDS`.
# usage: experiments/pack_warp.sh DIR [VERSION]   (about 6 minutes on 2 cores)
set -euo pipefail
dir=${1:?usage: experiments/pack_warp.sh DIR [VERSION]}
version=${2:-1.20.1}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
python3 -m pip download -q --no-deps --only-binary=:all: --platform manylinux_2_28_x86_64 \
  -d "$tmp/wheel" "warp-lang==$version"
python3 -m pip install -q --no-deps --no-compile --target "$tmp/site" "$tmp"/wheel/*.whl
(cd "$tmp/site" && tar cf - --exclude=warp/bin/warp-clang.so --exclude=warp/examples --exclude=warp/tests \
  --exclude=__pycache__ warp "warp_lang-$version.dist-info") |
  xz -T2 -9e --lzma2=preset=9e,dict=256MiB > "$tmp/warp.tar.xz"
split -b 14000000 -d -a 1 "$tmp/warp.tar.xz" "$tmp/wpart."
rm -rf "$dir/w1" "$dir/w2"
mkdir -p "$dir/w1" "$dir/w2"
mv "$tmp/wpart.0" "$dir/w1/"
mv "$tmp"/wpart.[1-9] "$dir/w2/"
sha256sum "$tmp/warp.tar.xz" | cut -d' ' -f1 > "$dir/w2/sha256"
du -sh "$dir/w1" "$dir/w2"
