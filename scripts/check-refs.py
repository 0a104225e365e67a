#!/usr/bin/env python3
"""Fails on a reference to a file or directory of this repository that does not exist.

Scans the repository's text files (tracked, plus new files git does not ignore; binaries,
`data/` and lock files skipped) for:

  (a) markdown links `[text](path)` with a relative path (resolved against the linking
      file's folder; a leading `/` means the repository root);
  (b) backticked paths such as `docs/METHOD.md` or `src/cmd/learner.rs`: a token that
      contains a `/` and either starts with a top-level folder of the repository or ends in
      a known source/doc extension (resolved against the root, or the referencing file's
      folder or one of its parents, so a crate's README may name its own `src/` files);
  (c) any mention of the docs that used to live outside the repository (a path into the
      parent's shared folder, or `spec/<name>.md`);
  (d) a bare upper-case doc name (capitals and ".md") neither next to the referencing file
      nor at the root: write its folder too, as in `docs/ARCHITECTURE.md`.

Globs (`configs/*.toml`) must match at least one file. Tokens with placeholders (`<name>`,
`{a,b}`, `$VAR`, `...`), URLs and `REPO:path` references to other repositories
(`pcg:scripts/train.py`, see docs/METHOD.md) are not checked.

Usage: python3 scripts/check-refs.py [--root DIR] [--self-test]
Prints `file:line: missing reference 'X'` per offender and exits 1 if there is any.
"""

from __future__ import annotations

import argparse
import glob
import os
import re
import subprocess
import sys
import tempfile

# Paths that exist only once something ran: run folders, the paper's converted datasets
# (not bundled), build output and the Python virtual environments made by scripts/setup.sh.
# `deploy/.env` is the optional file of docker compose variables a user writes, `deploy/tls`
# the Swarm stack's certificates a user makes with `headstart certs`.
GENERATED_PREFIXES = ("runs/", "data/paper/", "target/", ".venv", "deploy/.env", "deploy/tls")

# Files never scanned: bundled data and generated lock files.
SKIP_PREFIXES = ("data/",)
SKIP_SUFFIXES = (".lock",)

# A token without a top-level folder is checked only if it ends in one of these.
KNOWN_EXTENSIONS = (
    ".rs", ".md", ".py", ".sh", ".toml", ".c", ".h", ".proto", ".yml", ".yaml", ".json", ".txt",
)

MARKDOWN_LINK = re.compile(r"\[[^\]\n]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
BACKTICK_SPAN = re.compile(r"`([^`\n]+)`")
# Built from pieces so this file does not mention what it forbids.
OLD_SHARED = re.compile(r"\.\." + r"/shared\b[\w./-]*")
OLD_SPEC = re.compile(r"(?<![\w/.-])spec/[\w-]+\.md")
BARE_DOC = re.compile(r"(?<![\w/.:-])([A-Z][A-Z0-9_-]+\.md)\b")
PLACEHOLDER = re.compile(r"[<>{}$%]|\.\.\.|…")
EXTERNAL = re.compile(r"^[A-Za-z][\w.+-]*:")  # scheme (grpc://, https:) or REPO:path
GLOB_CHARS = re.compile(r"[*?\[]")


def listed_files(root: str) -> list[str]:
    out = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=root,
        check=True,
        capture_output=True,
    ).stdout
    names = sorted({n for n in out.decode("utf-8", "replace").split("\0") if n})
    return [n for n in names if os.path.isfile(os.path.join(root, n))]


def read_text(path: str) -> str | None:
    with open(path, "rb") as f:
        data = f.read()
    if b"\0" in data[:8192]:
        return None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return None


class Checker:
    def __init__(self, root: str):
        self.root = os.path.abspath(root)
        self.files = listed_files(self.root)
        self.top_dirs = {f.split("/", 1)[0] for f in self.files if "/" in f}
        self.top_dirs.update(p.rstrip("/").split("/", 1)[0] for p in GENERATED_PREFIXES)

    def exists(self, rel: str) -> bool:
        rel = rel.rstrip("/") or "."
        full = os.path.normpath(os.path.join(self.root, rel))
        if not (full == self.root or full.startswith(self.root + os.sep)):
            return False  # points outside the repository
        if GLOB_CHARS.search(rel):
            return bool(glob.glob(full))
        return os.path.exists(full)

    @staticmethod
    def generated(rel: str) -> bool:
        rel = os.path.normpath(rel).replace(os.sep, "/")
        return any(rel == p.rstrip("/") or rel.startswith(p) for p in GENERATED_PREFIXES)

    def bases(self, source: str) -> list[str]:
        """The root and every folder from the source file's up to the root."""
        parts = source.split("/")[:-1]
        return [""] + ["/".join(parts[:i]) for i in range(len(parts), 0, -1)]

    def resolves(self, token: str, source: str) -> bool:
        for base in self.bases(source):
            rel = os.path.join(base, token) if base else token
            if self.generated(rel) or self.exists(rel):
                return True
        return False

    def check_link(self, target: str, source: str) -> bool:
        target = target.split("#", 1)[0].split("?", 1)[0]
        if not target or EXTERNAL.match(target) or PLACEHOLDER.search(target):
            return True
        if target.startswith("/"):
            rel = target.lstrip("/")
        else:
            rel = os.path.normpath(os.path.join(os.path.dirname(source), target))
        return self.generated(rel) or self.exists(rel)

    def path_token(self, token: str) -> str | None:
        """The repository path a backticked token names, or None if it names none."""
        token = token.strip("\"'(),;.").rsplit("=", 1)[-1]  # NAME=path, --flag=path
        token = re.sub(r":\d+(-\d+)?$", "", token)  # file.rs:42
        if "/" not in token or token.startswith(("/", "~", "-")):
            return None
        if EXTERNAL.match(token) or PLACEHOLDER.search(token):
            return None
        if token.startswith("./"):
            token = token[2:]
        first = token.split("/", 1)[0]
        if first in self.top_dirs or first == "..":
            return token
        if token.rstrip("/").endswith(KNOWN_EXTENSIONS):
            return token
        return None

    def scan(self, source: str, text: str) -> list[tuple[int, str]]:
        found: list[tuple[int, str]] = []
        markdown = source.endswith(".md")
        for number, line in enumerate(text.splitlines(), 1):
            for m in OLD_SHARED.finditer(line):
                found.append((number, m.group(0).rstrip(".")))
            for m in OLD_SPEC.finditer(line):
                if not self.resolves(m.group(0), source):
                    found.append((number, m.group(0)))
            for m in BARE_DOC.finditer(line):
                name = m.group(1)
                if not (self.exists(name) or self.exists(os.path.join(os.path.dirname(source), name))):
                    found.append((number, name))
            for m in MARKDOWN_LINK.finditer(line):
                target = m.group(1)
                if not markdown and "/" not in target and not target.endswith(KNOWN_EXTENSIONS):
                    continue  # `a[i](x)` in code, not a link
                if "::" in target:
                    continue  # a rustdoc intra-doc link
                if not self.check_link(target, source):
                    found.append((number, target))
            for m in BACKTICK_SPAN.finditer(line):
                for word in m.group(1).split():
                    token = self.path_token(word)
                    if token is not None and not self.resolves(token, source):
                        found.append((number, token))
        return found

    def run(self) -> list[str]:
        problems = []
        for source in self.files:
            if source.startswith(SKIP_PREFIXES) or source.endswith(SKIP_SUFFIXES):
                continue
            text = read_text(os.path.join(self.root, source))
            if text is None:
                continue
            seen = set()
            for number, ref in self.scan(source, text):
                if (number, ref) not in seen:
                    seen.add((number, ref))
                    problems.append(f"{source}:{number}: missing reference '{ref}'")
        return problems


def self_test() -> None:
    """One good and one dangling reference of each kind: exactly the dangling ones flagged."""
    # Built from pieces, so that this file itself holds no dangling reference.
    def code(path: str) -> str:
        return "\x60" + path + "\x60"

    def link(text: str, path: str) -> str:
        return "[" + text + "](" + path + ")"

    good, gone, also_gone = "docs/" + "good.md", "docs/" + "gone.md", "docs/" + "also-gone.md"
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run(["git", "init", "-q", tmp], check=True)
        os.makedirs(os.path.join(tmp, "docs"))
        with open(os.path.join(tmp, good), "w") as f:
            f.write("# good\n")
        with open(os.path.join(tmp, "README.md"), "w") as f:
            f.write(f"See {code(good)} and {link('it', good)}.\n")
            f.write(f"Not {code(gone)}.\n")
            f.write(f"Nor {link('that', also_gone)}.\n")
            f.write(f"Generated: {code('runs/x/metrics.jsonl')}; glob {code('docs/*.md')}.\n")
            f.write(f"Elsewhere: {code('pcg:scripts/train.py')}, {code('grpc://host:1/x.rs')}.\n")
            f.write("Old: " + "spec" + "/method.md 1.1 and " + ".." + "/shared/X.md.\n")
        problems = Checker(tmp).run()
        expected = [
            f"README.md:2: missing reference '{gone}'",
            f"README.md:3: missing reference '{also_gone}'",
            "README.md:6: missing reference '" + ".." + "/shared/X.md'",
            "README.md:6: missing reference '" + "spec" + "/method.md'",
        ]
        assert problems == expected, f"self-test: got {problems}, expected {expected}"
    print("check-refs self-test: ok")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--root", default=os.path.join(os.path.dirname(__file__), ".."))
    parser.add_argument("--self-test", action="store_true", help="test the checker itself")
    args = parser.parse_args()
    if args.self_test:
        self_test()
        return 0
    problems = Checker(args.root).run()
    for problem in problems:
        print(problem)
    if problems:
        print(f"check-refs: {len(problems)} missing reference(s)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
