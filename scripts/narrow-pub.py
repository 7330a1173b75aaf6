#!/usr/bin/env python3
"""Narrow `pub` items to `pub(crate)` where no other crate needs them, compiler-guided.

usage: scripts/narrow-pub.py REPO PATH...   (files or folders under REPO, relative; e.g.
       `scripts/narrow-pub.py . crates/core/src src`), or REPO --resume (take the `pub(crate)`
       lines of the working tree's uncommitted diff as the narrowed set and go on checking), or
       REPO --since=REV PATH... (narrow only the `pub` lines added since the commit REV).

The rule it keeps (ARCHITECTURE.md, "Conventions"): an item is `pub` only when another crate of
the workspace (the service, the binary, an integration test, a bench) or a public signature
needs it; `pub(crate)` elsewhere. Only visibility changes, so behaviour stays bit for bit.
Run it after adding rooms or moving code; each round is one `cargo check` of the workspace.

1. Every `pub <item>` line in the given .rs files (not the crate roots' room declarations)
   becomes `pub(crate) <item>`; the changed lines are remembered.
2. `cargo check` (workspace, all targets; and the plain lib/bin build) is run; every changed line
   that a diagnostic points at (a private-item error's definition, a private_interfaces warning's
   type, a dead-code or unused-import warning on a now-crate-visible item) gets its `pub` back.
3. Repeat until nothing points at a changed line; any other error stops the script.
"""
import json
import os
import re
import subprocess
import sys

ITEM = re.compile(
    r"^(\s*)pub (?=(?:async |unsafe |const |extern \"C\" )*(?:fn|struct|enum|trait|const|type|static|use|mod|union)\b)"
)
CRATE_ROOTS = {"src/lib.rs", "crates/core/src/lib.rs", "src/main.rs"}


def rs_files(repo, paths):
    for p in paths:
        full = os.path.join(repo, p)
        if os.path.isfile(full):
            yield p
            continue
        for d, _, fs in os.walk(full):
            for f in fs:
                if f.endswith(".rs"):
                    yield os.path.relpath(os.path.join(d, f), repo)


def added_lines(repo, rev=None, containing=""):
    """Per file, the numbers of the lines `git diff -U0 [rev]` shows as added (those holding
    `containing`): the lines to narrow with `--since=REV`, or a previous run's narrowed lines."""
    cmd = ["git", "diff", "-U0"] + ([rev] if rev else [])
    out = subprocess.run(cmd, cwd=repo, capture_output=True, text=True).stdout
    added, rel, ln = {}, None, 0
    for line in out.splitlines():
        if line.startswith("+++ "):
            rel = line[6:]
        elif line.startswith("@@"):
            ln = int(re.search(r"\+(\d+)", line).group(1))
        elif line.startswith("+") and rel:
            if containing in line:
                added.setdefault(rel, set()).add(ln)
            ln += 1
    return added


def narrow(repo, paths, keep, only=None):
    changed = {}
    for rel in rs_files(repo, paths):
        if rel in CRATE_ROOTS:
            continue
        full = os.path.join(repo, rel)
        lines = open(full).read().split("\n")
        hit = False
        for i, line in enumerate(lines):
            m = ITEM.match(line)
            if not m:
                continue
            if any(k in line for k in keep.get(rel, ())):
                continue
            if only is not None and (i + 1) not in only.get(rel, ()):
                continue
            lines[i] = ITEM.sub(lambda m: m.group(1) + "pub(crate) ", line, count=1)
            changed.setdefault(rel, set()).add(i + 1)
            hit = True
        if hit:
            open(full, "w").write("\n".join(lines))
    return changed


def ancestors(repo, changed, rel):
    """The narrowed `mod` declarations of the modules that contain file `rel`."""
    out = []
    while True:
        d, f = os.path.split(rel)
        name = os.path.splitext(f)[0]
        if name == "mod":
            d, name = os.path.split(d)
        parent = None
        for cand in (os.path.join(d, "mod.rs"), d + ".rs", os.path.join(d, "lib.rs")):
            if cand != rel and os.path.isfile(os.path.join(repo, cand)):
                parent = cand
                break
        if parent is None:
            return out
        text = open(os.path.join(repo, parent)).read().split("\n")
        for i, t in enumerate(text):
            if re.match(r"\s*pub\(crate\) mod " + re.escape(name) + r"\s*;", t) and (i + 1) in changed.get(parent, ()):
                out.append((parent, i + 1))
        if parent.endswith("lib.rs"):
            return out
        rel = parent


def spans_of(diag):
    for s in diag.get("spans", []):
        yield s
    for c in diag.get("children", []):
        yield from spans_of(c)


def owner(repo, changed, rel, start, end):
    """The changed line whose statement covers lines start..end (a multi-line `use` too)."""
    lines = changed.get(rel, ())
    for ln in range(start, end + 1):
        if ln in lines:
            return ln
    text = open(os.path.join(repo, rel)).read().split("\n")
    for ln in range(start - 1, max(0, start - 40), -1):
        t = text[ln - 1]
        if ln in lines:
            return ln if "use " in t and "{" in t else None
        if t.rstrip().endswith((";", "}")):
            return None
    return None


def by_name(repo, changed, name):
    pat = re.compile(r"pub\(crate\) (?:async |unsafe |const |extern \"C\" )*(?:fn|struct|enum|trait|const|type|static|mod|union) " + re.escape(name) + r"\b")
    for rel, lines in changed.items():
        text = open(os.path.join(repo, rel)).read().split("\n")
        for ln in lines:
            if pat.search(text[ln - 1]):
                yield rel, ln
            elif text[ln - 1].lstrip().startswith("pub(crate) use "):
                stmt = ""
                for t in text[ln - 1 : ln + 40]:
                    stmt += t
                    if ";" in t:
                        break
                if re.search(r"\b" + re.escape(name) + r"\b", stmt):
                    yield rel, ln


def restore(repo, rel, line_no):
    full = os.path.join(repo, rel)
    lines = open(full).read().split("\n")
    lines[line_no - 1] = lines[line_no - 1].replace("pub(crate) ", "pub ", 1)
    open(full, "w").write("\n".join(lines))


RESTORE_CODES = {"E0603", "E0624", "E0364", "E0365", "E0616", "E0451"}
RESTORE_LINTS = {"dead_code", "unused_imports", "private_interfaces", "private_bounds", "unreachable_pub"}


def check(repo):
    diags = []
    for args in (["--workspace", "--all-targets"], ["--workspace"]):
        p = subprocess.run(
            ["cargo", "check", *args, "--message-format=json", "-q"],
            cwd=repo, capture_output=True, text=True,
        )
        for line in p.stdout.splitlines():
            try:
                msg = json.loads(line)
            except json.JSONDecodeError:
                continue
            if msg.get("reason") == "compiler-message":
                diags.append(msg["message"])
    return diags


def main():
    repo, paths = sys.argv[1], sys.argv[2:]
    keep = {}
    if paths == ["--resume"]:
        changed = added_lines(repo, containing="pub(crate) ")
    elif paths and paths[0].startswith("--since="):
        changed = narrow(repo, paths[1:], keep, added_lines(repo, paths[0][8:]))
    else:
        changed = narrow(repo, paths, keep)
    total = sum(len(v) for v in changed.values())
    print(f"narrowed {total} items in {len(changed)} files", flush=True)
    for rnd in range(1, 30):
        diags = check(repo)
        todo = set()
        stray = []
        for d in diags:
            code = (d.get("code") or {}).get("code") or ""
            if code in RESTORE_CODES or code in RESTORE_LINTS:
                found = False
                if code in ("E0364", "E0365"):
                    m = re.match(r"`([A-Za-z0-9_]+)` is only public within the crate", d["message"])
                    if m:
                        for rel, ln in by_name(repo, changed, m.group(1)):
                            todo.add((rel, ln))
                            found = True
                for s in spans_of(d):
                    rel = s["file_name"]
                    ln = owner(repo, changed, rel, s["line_start"], s["line_end"])
                    if ln is not None:
                        todo.add((rel, ln))
                        found = True
                if not found and code in ("dead_code", "unused_imports"):
                    for sp in d.get("spans", []):
                        for a in ancestors(repo, changed, sp["file_name"]):
                            todo.add(a)
                            found = True
                if not found and d["level"] == "error":
                    stray.append(d)
            elif d["level"] == "error":
                stray.append(d)
        for rel, ln in sorted(todo):
            restore(repo, rel, ln)
            changed[rel].discard(ln)
        left = sum(len(v) for v in changed.values())
        print(f"round {rnd}: {len(todo)} restored, {left} stay pub(crate), {len(stray)} other errors", flush=True)
        if not todo:
            for d in stray[:20]:
                print(d.get("rendered", d["message"]))
            if stray:
                sys.exit(1)
            break
    print(f"done: {total} -> {sum(len(v) for v in changed.values())} items narrowed")


if __name__ == "__main__":
    main()
