#!/usr/bin/env python3
"""Reports import circles among the files of src/: files that name each other's items, directly
or through a cycle, by `crate::...`, `super::...` or `self::...` paths (in `use` declarations
and inline in code).

A file's edges go to the file that defines the module a path names (the longest prefix of the
path that is a module file). Edges from a module to its own submodules (a `mod.rs` re-exporting
or calling its children) are the module tree, not a circle, and are left out; a child using its
parent's items is kept. Edges inside `#[cfg(test)]` modules (a test comparing one kernel with
another as its oracle) are left out unless --tests is given, and then marked as test-only.
With --doc-links, paths in doc comments (rustdoc links such as [`crate::nets::cce`]) count
too: a reader follows them like imports.

Usage: python3 scripts/import_cycles.py [--tests] [--doc-links] [SRC_DIR]
Exit status 1 when a circle is found.
"""

import os
import re
import sys


def strip(text):
    """Source without comments, string and char literals (kept as blanks, lines preserved)."""
    out = []
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            i = n if j < 0 else j
        elif text.startswith("/*", i):
            depth, i = 1, i + 2
            while i < n and depth:
                if text.startswith("/*", i):
                    depth, i = depth + 1, i + 2
                elif text.startswith("*/", i):
                    depth, i = depth - 1, i + 2
                else:
                    if text[i] == "\n":
                        out.append("\n")
                    i += 1
        elif c == "r" and re.match(r'r#*"', text[i:]) and (i == 0 or not (text[i - 1].isalnum() or text[i - 1] == "_")):
            m = re.match(r'r(#*)"', text[i:])
            end = '"' + m.group(1)
            j = text.find(end, i + len(m.group(0)))
            j = n if j < 0 else j + len(end)
            out.append('""' + "\n" * text.count("\n", i, j))
            i = j
        elif c == '"':
            j = i + 1
            while j < n and text[j] != '"':
                j += 2 if text[j] == "\\" else 1
            out.append('""' + "\n" * text.count("\n", i, j))
            i = j + 1
        elif c == "'":
            m = re.match(r"'(\\.[^']*|[^\\'])'", text[i:])
            if m:
                out.append("' '")
                i += len(m.group(0))
            else:  # a lifetime
                out.append(c)
                i += 1
        else:
            out.append(c)
            i += 1
    return "".join(out)


def module_files(src):
    """Module path (tuple) -> file, for every .rs file under src (bin/ left out)."""
    mods = {}
    for root, _, files in os.walk(src):
        for f in files:
            if not f.endswith(".rs"):
                continue
            rel = os.path.relpath(os.path.join(root, f), src)
            parts = rel[:-3].split(os.sep)
            if parts[0] == "bin":
                continue
            if parts == ["lib"]:
                parts = []
            elif parts[-1] == "mod":
                parts = parts[:-1]
            mods[tuple(parts)] = rel
    return mods


def paths_in_use(tree):
    """Expands a `use` tree (`a::{b, c::{d, e}}`) into its paths."""
    tree = tree.strip()
    depth, brace = 0, None
    for i, ch in enumerate(tree):
        if ch == "{":
            if depth == 0:
                brace = i
            depth += 1
        elif ch == "}":
            depth -= 1
    if brace is None:
        return [tree.split(" as ")[0].strip()]
    prefix = tree[:brace].rstrip(":").strip()
    inner = tree[brace + 1 : tree.rfind("}")]
    parts, depth, cur = [], 0, ""
    for ch in inner:
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
            continue
        depth += ch == "{"
        depth -= ch == "}"
        cur += ch
    parts.append(cur)
    out = []
    for p in parts:
        if p.strip():
            for sub in paths_in_use(p):
                out.append(prefix + "::" + sub if prefix else sub)
    return out


IDENT = r"[A-Za-z_][A-Za-z0-9_]*"
PATH = re.compile(r"(?<![A-Za-z0-9_:])((?:crate|super|self)(?:::(?:" + IDENT + r"))+)")


def resolve(cur, p, mods):
    """The module file a path names from module `cur`, and the module path it resolved to."""
    segs = [s.strip() for s in p.split("::") if s.strip()]
    base = list(cur)
    if segs and segs[0] == "crate":
        base, segs = [], segs[1:]
    else:
        while segs and segs[0] in ("super", "self"):
            if segs[0] == "super":
                base = base[:-1]
            segs = segs[1:]
    full = tuple(base) + tuple(s for s in segs if s not in ("*", "self"))
    for k in range(len(full), -1, -1):
        if full[:k] in mods:
            return mods[full[:k]], full[:k]
    return None, ()


def doc_edges(rel, modpath, text, mods):
    """(target file, module, line, test-only) for each path in a doc comment."""
    found = []
    for line, src_line in enumerate(text.splitlines(), 1):
        t = src_line.strip()
        if not (t.startswith("///") or t.startswith("//!")):
            continue
        for m in PATH.finditer(t):
            target, tmod = resolve(modpath, m.group(1), mods)
            if target and target != rel:
                found.append((target, tmod, line, False))
    return found


def edges_of(rel, modpath, text, mods):
    """(target file, module, line, test-only) for each path in `text` that leaves the file."""
    code = strip(text)
    # Inline modules: (module path, closing depth, test-only) on a stack.
    stack = [(modpath, -1, False)]
    depth = 0
    found = []
    use_re = re.compile(r"\buse\s+([^;]*);")
    pending_test = False
    tokens = re.finditer(r"#\[cfg\(test\)\]|\bmod\s+(" + IDENT + r")\s*\{|\{|\}|\buse\s+[^;]*;|" + PATH.pattern, code)
    for m in tokens:
        tok = m.group(0)
        line = code.count("\n", 0, m.start()) + 1
        cur, _, test = stack[-1]
        if tok.startswith("#[cfg(test)]"):
            pending_test = True
            continue
        if tok.startswith("mod"):
            depth += 1
            stack.append((cur + (m.group(1),), depth, test or pending_test or m.group(1) == "tests"))
            pending_test = False
            continue
        if tok == "{":
            depth += 1
            continue
        if tok == "}":
            if stack[-1][1] == depth:
                stack.pop()
            depth -= 1
            continue
        if tok.startswith("use"):
            paths = paths_in_use(use_re.match(tok).group(1))
            is_test = test or pending_test
        else:
            paths = [tok]
            is_test = test
        if not tok.startswith("use"):
            pending_test = False
        for p in paths:
            target, tmod = resolve(cur, p, mods)
            if target and target != rel:
                found.append((target, tmod, line, is_test))
    return found


def sccs(graph):
    """Tarjan's strongly connected components of size > 1."""
    index, low, on, stack, out = {}, {}, set(), [], []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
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
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    no_tests = "--tests" not in sys.argv
    docs = "--doc-links" in sys.argv
    src = args[0] if args else os.path.join(os.path.dirname(__file__), "..", "src")
    mods = module_files(src)
    by_file = {f: m for m, f in mods.items()}
    graph, why = {}, {}
    for rel, modpath in sorted(by_file.items()):
        with open(os.path.join(src, rel), encoding="utf-8") as fh:
            text = fh.read()
        edges = edges_of(rel, modpath, text, mods)
        if docs:
            edges += doc_edges(rel, modpath, text, mods)
        for target, tmod, line, test in edges:
            if no_tests and test:
                continue
            # a module's own submodules: the module tree, not a circle
            if tmod[: len(modpath)] == modpath and len(tmod) > len(modpath):
                continue
            graph.setdefault(rel, set()).add(target)
            why.setdefault((rel, target), []).append((line, test))
    comps = sccs(graph)
    for comp in comps:
        print("circle: " + ", ".join(comp))
        members = set(comp)
        for a in comp:
            for b in sorted(graph.get(a, ())):
                if b in members:
                    lines = why[(a, b)]
                    tag = " (test only)" if all(t for _, t in lines) else ""
                    print(f"  {a} -> {b}: line {', '.join(str(l) for l, _ in lines[:6])}{tag}")
    print(f"{len(comps)} circle(s)")
    return 1 if comps else 0


if __name__ == "__main__":
    sys.exit(main())
