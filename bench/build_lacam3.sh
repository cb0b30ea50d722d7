#!/usr/bin/env bash
# Build LaCAM3 (github Kei18/lacam3, commit 1a269b7, default settings) for bench/lacam3.py; print the binary's path.
#
#   bench/build_lacam3.sh [LACAM3_GIT_DIR_OR_SOURCE_TREE] [ARGPARSE_GIT_DIR_OR_SOURCE_TREE]
#
# LACAM3...: a bare git directory, a clone, or a plain source tree (default: the newest /work/.mirror/Kei18+lacam3*
# directory). From git, commit 1a269b7 is extracted (the newest commit, with a warning, when it is absent). The
# argparse submodule (third_party/argparse, github p-ranav/argparse) comes from the second argument (default: the
# newest /work/.mirror/p-ranav+argparse* directory) at the commit the lacam3 tree pins, unless the tree has it.
# Sources go to .cache/lacam3/src, the Release build to .cache/lacam3/src/build; an existing build is reused
# (FORCE=1 rebuilds). JOBS sets the build's parallelism (default 2). Logs go to stderr, the path to stdout.
set -euo pipefail

COMMIT=1a269b7
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
DEST="$ROOT/.cache/lacam3/src"
BIN="$DEST/build/main"
STAMP="$DEST/.lacam3-commit"

log() { echo "build_lacam3: $*" >&2; }
die() { log "$*"; exit 1; }

newest() {  # newest directory matching a glob, preferring its repo/ subdirectory (the fetch tool's layout)
  local d
  d="$(ls -1dt $1 2>/dev/null | head -n 1 || true)"
  [ -n "$d" ] || return 0
  if [ -d "$d/repo" ]; then echo "$d/repo"; else echo "$d"; fi
}

git_dir_of() {  # the git directory of a bare repo or a clone; empty for a plain tree
  local d="$1"
  if [ -d "$d/.git" ] || [ -f "$d/.git" ]; then git -C "$d" rev-parse --absolute-git-dir 2>/dev/null || true
  elif git --git-dir="$d" rev-parse --git-dir >/dev/null 2>&1; then (cd "$d" && pwd)
  fi
}

SRC="${1:-$(newest '/work/.mirror/Kei18+lacam3*')}"
ARGPARSE="${2:-$(newest '/work/.mirror/p-ranav+argparse*')}"
[ -n "$SRC" ] && [ -d "$SRC" ] || die "no lacam3 source: pass a git directory or source tree (got '${SRC}')"

if [ -x "$BIN" ] && [ -f "$STAMP" ] && [ "${FORCE:-0}" != 1 ]; then
  log "already built: $(head -n 1 "$STAMP") (FORCE=1 rebuilds)"
  echo "$BIN"
  exit 0
fi

rm -rf "$DEST"
mkdir -p "$DEST"
GIT="$(git_dir_of "$SRC")"
if [ -n "$GIT" ]; then
  if rev="$(git --git-dir="$GIT" rev-parse --verify -q "$COMMIT^{commit}")"; then :; else
    rev="$(git --git-dir="$GIT" rev-parse --verify HEAD^{commit})"
    log "WARNING: commit $COMMIT is not in $GIT: building the newest commit ${rev:0:7} instead"
  fi
  # Only what the build needs: mirrors may lack large blobs (scripts/scen/*.zip), which would stop `git archive`.
  paths=()
  for p in CMakeLists.txt main.cpp lacam3 tests assets LICENCE.txt README.md; do
    git --git-dir="$GIT" cat-file -e "$rev:$p" 2>/dev/null && paths+=("$p")
  done
  git --git-dir="$GIT" archive "$rev" -- "${paths[@]}" 2> >(grep -v '^error: invalid object' >&2) | tar -x -C "$DEST"
  pin="$(git --git-dir="$GIT" ls-tree "$rev" third_party/argparse | awk '$2 == "commit" {print $3}')"
  echo "$(git --git-dir="$GIT" rev-parse "$rev") from $GIT" > "$STAMP"
else
  log "WARNING: $SRC is not a git repository: copying it as it is (its commit cannot be checked)"
  (cd "$SRC" && tar --exclude=./build -cf - .) | tar -x -C "$DEST"
  pin=""
  echo "source tree $SRC (commit unknown)" > "$STAMP"
fi

if [ ! -f "$DEST/third_party/argparse/CMakeLists.txt" ]; then
  [ -n "$ARGPARSE" ] && [ -d "$ARGPARSE" ] || die "the argparse submodule is missing: pass github p-ranav/argparse" \
    "(git directory or source tree) as the second argument"
  rm -rf "$DEST/third_party/argparse"
  mkdir -p "$DEST/third_party/argparse"
  AGIT="$(git_dir_of "$ARGPARSE")"
  if [ -n "$AGIT" ]; then
    arev="${pin:-HEAD}"
    git --git-dir="$AGIT" rev-parse --verify -q "$arev^{commit}" >/dev/null \
      || { log "WARNING: argparse commit $arev is not in $AGIT: using its newest commit"; arev=HEAD; }
    git --git-dir="$AGIT" archive "$arev" | tar -x -C "$DEST/third_party/argparse"
    echo "argparse $(git --git-dir="$AGIT" rev-parse "$arev") from $AGIT" >> "$STAMP"
  else
    (cd "$ARGPARSE" && tar -cf - .) | tar -x -C "$DEST/third_party/argparse"
    echo "argparse source tree $ARGPARSE" >> "$STAMP"
  fi
fi

log "building $(head -n 1 "$STAMP") in $DEST/build"
mv "$STAMP" "$STAMP.pending"  # a failed build leaves no stamp, so the next run starts over
cmake -S "$DEST" -B "$DEST/build" -DCMAKE_BUILD_TYPE=Release >&2
cmake --build "$DEST/build" -j"${JOBS:-2}" --target main >&2
[ -x "$BIN" ] || die "the build produced no $BIN"
mv "$STAMP.pending" "$STAMP"
echo "$BIN"
