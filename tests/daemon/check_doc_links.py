#!/usr/bin/env python3
"""check_doc_links.py DOCDIR: every relative reference in the Markdown files under DOCDIR (the
package's /usr/share/doc/magcal, as installed or as unpacked from the .deb) names a file or a
directory that is there too. Prints each reference that does not, and exits 1 if any.

Two kinds of reference: a Markdown link or image, `[text](path)`, resolved against the
directory of the file it is in (a symlinked file against the link's own directory, where a
reader opens it); and a path written in the text, `web/API.md`, which the project's documents
write from the top of the tree, resolved against DOCDIR. URLs, anchors and absolute paths are
not references to the package's files."""
import os
import re
import sys

LINK = re.compile(r"\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
# A path of two or more parts ending in .md, not inside a longer word, URL or absolute path.
TEXT_PATH = re.compile(r"(?<![\w./:-])((?:[A-Za-z0-9_-]+/)+[A-Za-z0-9_.-]+\.md)\b")


def references(text):
    for match in LINK.finditer(text):
        target = match.group(1).split("#", 1)[0]
        if target and not re.match(r"^[a-z][a-z0-9+.-]*:", target) and not target.startswith("/"):
            yield "link", target
    for match in TEXT_PATH.finditer(LINK.sub("]()", text)):
        yield "text", match.group(1)


def main():
    if len(sys.argv) != 2:
        sys.exit("usage: check_doc_links.py DOCDIR")
    docdir = sys.argv[1]
    docs = []
    for top, _, files in os.walk(docdir, followlinks=False):
        docs += [os.path.join(top, f) for f in sorted(files) if f.endswith(".md")]
    if not docs:
        sys.exit(f"check_doc_links: no Markdown files under {docdir}")
    missing = []
    for doc in docs:
        with open(doc, encoding="utf-8") as f:
            text = f.read()
        for kind, target in references(text):
            base = os.path.dirname(doc) if kind == "link" else docdir
            if not os.path.exists(os.path.join(base, target)):
                missing.append(f"{os.path.relpath(doc, docdir)}: {kind} {target}")
    for line in sorted(set(missing)):
        print(f"unresolved: {line}")
    print(f"check_doc_links: {len(docs)} documents, {len(set(missing))} unresolved references")
    sys.exit(1 if missing else 0)


if __name__ == "__main__":
    main()
