"""Replaces one table of docs/benchmarks.md with a tool's --markdown output.

    .venv/bin/python tools/bench/speed.py scene.blend --markdown | tee /tmp/speed.log
    .venv/bin/python tools/bench/splice.py speed /tmp/speed.log [--doc docs/benchmarks.md]

The document marks each table with `<!-- table: NAME -->` and
`<!-- end table: NAME -->`; everything between them is replaced by the last
Markdown block of the log: from its last header line (the one
tools/runinfo.py writes, starting "*YYYY-") to the end, Blender's own
progress lines ("Fra:") left out.
"""

import argparse
import os
import re
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
HEADER = re.compile(r"^\*\d{4}-\d{2}-\d{2} ")


def markdown_block(text):
    lines = [ln for ln in text.splitlines() if not ln.startswith("Fra:")]
    starts = [i for i, ln in enumerate(lines) if HEADER.match(ln)]
    if not starts:
        raise ValueError("no --markdown header line in the log (was the tool run with --markdown?)")
    return "\n".join(lines[starts[-1]:]).strip() + "\n"


def splice(doc, name, block):
    begin, end = f"<!-- table: {name} -->", f"<!-- end table: {name} -->"
    i, j = doc.find(begin), doc.find(end)
    if i < 0 or j < i:
        raise ValueError(f"no '{begin}' ... '{end}' in the document")
    return doc[:i + len(begin)] + "\n" + block + doc[j:]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("name", help="the table's name in the document's markers")
    p.add_argument("log", help="the tool's output, or - for standard input")
    p.add_argument("--doc", default=os.path.join(ROOT, "docs", "benchmarks.md"))
    a = p.parse_args(argv)
    text = sys.stdin.read() if a.log == "-" else open(a.log, encoding="utf-8").read()
    try:
        with open(a.doc, encoding="utf-8") as f:
            doc = splice(f.read(), a.name, markdown_block(text))
    except ValueError as e:
        sys.exit(f"splice.py: error: {e}")
    with open(a.doc, "w", encoding="utf-8") as f:
        f.write(doc)
    print(f"splice.py: table '{a.name}' of {a.doc} replaced")
    return 0


if __name__ == "__main__":
    sys.exit(main())
