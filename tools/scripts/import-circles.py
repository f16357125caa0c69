#!/usr/bin/env python3
"""Import circles inside each crate of the workspace (issue 22).

usage: python3 tools/scripts/import-circles.py [ROOT]   (ROOT: the workspace, default .)

Each crate (a folder with Cargo.toml and src/, not in the root's `[workspace] exclude`)
is read on its own. A module is a file:
src/a.rs and src/a/mod.rs are `a`, src/a/b.rs is `a::b`; src/lib.rs, src/main.rs and
src/bin/* are the root. An arrow runs from a module to every module it names in code
(not in comments) by `crate::a::b…` (in a `use` line, a `use crate::{…}` group or inline)
or by `super::x` (the parent's sibling x; inside an inline `mod tests { … }` block,
`super::` is the file's own module). A path names the longest module it starts with.

Arrows between a module and its own ancestors are left out: a child is part of its parent
(`use super::Item` in a child, `child::Item` in the parent). A circle is a set of modules
where each reaches every other by arrows (a strongly connected component of two or more);
each is printed with one arrow that closes it. Exit status 1 when any crate has one.
"""

import os
import re
import sys
import tomllib
from collections import defaultdict

CRATE_PATH = re.compile(r"\bcrate::((?:[a-z_][a-z0-9_]*::)*[a-z_][a-z0-9_]*)")
CRATE_GROUP = re.compile(r"\bcrate::\{([^}]*)\}")
SUPER_PATH = re.compile(r"\bsuper::((?:[a-z_][a-z0-9_]*::)*[a-z_][a-z0-9_]*)")
SUPER_GROUP = re.compile(r"\bsuper::\{([^}]*)\}")


def modules_of(src):
    """{module path (tuple): file} for every .rs file under src."""
    mods = {}
    for d, _, files in os.walk(src):
        for f in files:
            if not f.endswith(".rs"):
                continue
            rel = os.path.relpath(os.path.join(d, f), src)[:-3].split(os.sep)
            if rel[0] == "bin" or rel in (["lib"], ["main"]):
                mod = ()
            elif rel[-1] == "mod":
                mod = tuple(rel[:-1])
            else:
                mod = tuple(rel)
            mods.setdefault(mod, []).append(os.path.join(d, f))
    return mods


def longest(mods, parts):
    """The longest module that the path `parts` starts with."""
    for n in range(len(parts), 0, -1):
        if tuple(parts[:n]) in mods:
            return tuple(parts[:n])
    return None


INLINE_MOD = re.compile(r"^(\s*)(pub(\([a-z]+\))? )?mod [a-z_][a-z0-9_]* \{")


def code_lines(path):
    """(inside an inline module, line) of the file's lines without comments; a
    `use …{…}` group joined on one line."""
    out, pending, inline_end = [], "", None
    with open(path, encoding="utf-8") as f:
        for line in f:
            s = line.split("//", 1)[0].rstrip()
            if inline_end is None:
                m = INLINE_MOD.match(s)
                if m:
                    inline_end = m.group(1) + "}"
                    continue
            elif s == inline_end:
                inline_end = None
                continue
            if pending:
                pending += " " + s.strip()
                if "}" in s:
                    out.append((inline_end is not None, pending))
                    pending = ""
                continue
            if re.search(r"(crate|super)::\{[^}]*$", s):
                pending = s
                continue
            out.append((inline_end is not None, s))
    return out


def arrows(mods):
    edges = defaultdict(set)
    for mod, files in mods.items():
        for path in files:
            for inline, line in code_lines(path):
                targets = []
                for g in CRATE_GROUP.findall(line):
                    targets += [t.strip().split("::") for t in g.split(",") if t.strip()]
                targets += [p.split("::") for p in CRATE_PATH.findall(line)]
                base = list(mod) if inline else list(mod[:-1])
                for g in SUPER_GROUP.findall(line):
                    targets += [base + t.strip().split("::") for t in g.split(",") if t.strip()]
                targets += [base + p.split("::") for p in SUPER_PATH.findall(line)]
                for t in targets:
                    to = longest(mods, t)
                    if to is None or to == mod:
                        continue
                    if to == mod[: len(to)] or mod == to[: len(mod)]:
                        continue  # an ancestor or a descendant: containment
                    edges[mod].add(to)
    return edges


def circles(nodes, edges):
    """Strongly connected components of two or more (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(10000)
    for v in sorted(nodes):
        if v not in index:
            visit(v)
    return out


def name(mod):
    return "::".join(mod) or "(root)"


def main():
    root = sys.argv[1] if len(sys.argv) > 1 else "."
    found = 0
    crates = []
    with open(os.path.join(root, "Cargo.toml"), "rb") as f:
        excluded = tomllib.load(f).get("workspace", {}).get("exclude", [])
    excluded = {os.path.normpath(os.path.join(root, e)) for e in excluded}
    for d, dirs, files in os.walk(root):
        dirs[:] = [x for x in dirs if x not in ("target", ".git", "node_modules")]
        if os.path.normpath(d) in excluded:
            dirs[:] = []
            continue
        if "Cargo.toml" in files and os.path.isdir(os.path.join(d, "src")):
            crates.append(d)
    for d in sorted(crates):
        mods = modules_of(os.path.join(d, "src"))
        edges = arrows(mods)
        rel = os.path.relpath(d, root)
        comps = circles(mods, edges)
        n_edges = sum(len(v) for v in edges.values())
        print(f"{rel}: {len(mods)} modules, {n_edges} arrows, {len(comps)} circles")
        for comp in comps:
            found += 1
            inside = set(comp)
            ring = "; ".join(
                f"{name(a)} -> {', '.join(name(b) for b in sorted(edges[a] & inside))}"
                for a in comp
            )
            print(f"  circle: {ring}")
    print(f"{found} circles in {len(crates)} crates")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
