#!/usr/bin/env python3
"""Write the package's machine-readable (DEP-5) copyright file: gradientd's own paragraphs
(packaging/debian/copyright) and one paragraph per Python distribution bundled in the venv.

Run with the venv's own interpreter, so that importlib.metadata sees exactly what was
installed; each bundled distribution gets the files it installed (by top-level directory),
its authors, the licence its metadata declares (SPDX names turned into DEP-5's where
they differ) and where its own licence texts are in the package.

Usage: VENV/bin/python packaging/make-copyright.py HEADER ROOT > copyright
  HEADER  packaging/debian/copyright        ROOT  the package's staging root
"""

from __future__ import annotations

import re
import sys
from importlib import metadata
from pathlib import Path

# Licences whose text Debian ships in /usr/share/common-licenses (base-files, Debian 12 and
# 13): a reference is enough. Not "BSD": that file is one particular (Berkeley) licence.
COMMON = {"Apache-2.0", "Artistic", "CC0-1.0", "GFDL-1.2", "GFDL-1.3", "GPL-1", "GPL-2",
          "GPL-3", "LGPL-2", "LGPL-2.1", "LGPL-3", "MPL-1.1", "MPL-2.0"}  # fmt: skip
# SPDX identifiers DEP-5 spells otherwise ("MIT" is ambiguous there: the MIT licence of
# PyPI is DEP-5's Expat).
SPDX_TO_DEP5 = {"MIT": "Expat", "BSD-2-Clause": "BSD-2-clause", "BSD-3-Clause": "BSD-3-clause"}
# Trove classifiers, for distributions that declare no SPDX name.
CLASSIFIER_TO_DEP5 = {
    "MIT License": "Expat",
    "Apache Software License": "Apache-2.0",
    "Python Software Foundation License": "PSF-2.0",
    "GNU Lesser General Public License v3 (LGPLv3)": "LGPL-3",
    "ISC License (ISCL)": "ISC",
}
LICENCE_FILE = re.compile(r"(LICEN[CS]E|COPYING|NOTICE|AUTHORS)", re.IGNORECASE)


def field(dist: metadata.Distribution, key: str) -> str:
    """A metadata field's first value, "" when it is missing."""
    return str((dist.metadata.get_all(key) or [""])[0])


def dep5_licence(dist: metadata.Distribution) -> tuple[str, str]:
    """(DEP-5 licence expression, what the metadata said)."""
    declared = field(dist, "License-Expression")
    said = f"License-Expression: {declared}"
    if not declared:
        short = field(dist, "License").strip()
        if short and "\n" not in short and len(short) < 60:  # a name, not a licence's text
            declared, said = short, f"License: {short}"
    if not declared:
        classifiers = dist.metadata.get_all("Classifier") or []
        found = [c.split(" :: ")[-1] for c in classifiers if c.startswith("License ::")]
        if not found:
            return "other", "no licence in its metadata"
        declared = " or ".join(CLASSIFIER_TO_DEP5.get(c, c) for c in found)
        return declared, "Classifier: License :: " + ", ".join(found)

    def name(m: re.Match[str]) -> str:
        word = m.group(0)
        if word in ("AND", "OR", "WITH"):
            return word.lower()
        gpl = re.fullmatch(r"((?:A|L)?GPL-[\d.]+?)(?:\.0)?-(only|or-later)", word)
        if gpl:
            return gpl.group(1) + ("+" if gpl.group(2) == "or-later" else "")
        return SPDX_TO_DEP5.get(word, word)

    return re.sub(r"[\w.+-]+", name, declared), said


def paragraphs(dist: metadata.Distribution, root: Path) -> tuple[str, set[str]]:
    """The Files paragraph of one bundled distribution, and the licence names it uses."""
    site = Path(str(dist.locate_file(""))).resolve()
    files: set[str] = set()
    texts: list[str] = []
    for f in dist.files or []:
        path = Path(str(dist.locate_file(f))).resolve()
        if path.suffix == ".pyc" or not path.exists():
            continue
        rel = path.relative_to(site) if path.is_relative_to(site) else None
        if rel is not None and len(rel.parts) > 1:
            files.add(f"{(site / rel.parts[0]).relative_to(root)}/*")
            if rel.parts[0].endswith(".dist-info") and LICENCE_FILE.search(rel.name):
                texts.append("/" + str(path.relative_to(root)))
        else:
            files.add(str(path.relative_to(root)))
    licence, said = dep5_licence(dist)
    name, version = field(dist, "Name"), field(dist, "Version")
    authors = field(dist, "Author") or field(dist, "Author-email") or f"the {name} authors"
    licence_dirs = sorted(
        {t.split("/licenses/")[0] + "/licenses/" for t in texts if "/licenses/" in t}
    )
    where = licence_dirs or sorted(texts) or ["(none shipped)"]
    vendored = sorted(f.split("/")[-2] for f in files if f.endswith(".libs/*"))
    comment = [
        f"{name} {version} from the Python Package Index; licence as its",
        f"metadata declares it ({said}). Its own licence texts: {', '.join(where)}.",
    ]
    if vendored:
        comment.append(
            f"Its wheel also carries shared libraries built with it ({', '.join(vendored)}):"
            " their licences are among those texts."
        )
    text = "\n".join([
        "Files: " + "\n ".join(sorted(files)),
        "Copyright: " + " ".join(authors.split()),
        "License: " + licence,
        "Comment: " + "\n ".join(wrap(" ".join(comment))),
    ])  # fmt: skip
    return text, set(re.findall(r"[\w.+-]+", licence)) - {"and", "or", "with"}


def wrap(text: str, width: int = 80) -> list[str]:
    lines, line = [], ""
    for word in text.split():
        if line and len(line) + 1 + len(word) > width:
            lines.append(line)
            line = word
        else:
            line = f"{line} {word}".strip()
    return [*lines, line]


def licence_paragraph(name: str) -> str:
    base = name.rstrip("+")
    if base in COMMON:
        text = (
            f"On Debian systems, the complete text of {base} can be found in"
            f' "/usr/share/common-licenses/{base}".'
        )
    else:
        text = (
            "The complete text, as each distribution under this licence ships it, is in that"
            " distribution's own licence texts, named in its paragraph above."
        )
    return f"License: {name}\n " + "\n ".join(wrap(text))


def main() -> None:
    if len(sys.argv) != 3:
        sys.exit(__doc__.strip().splitlines()[-2])
    header, root = Path(sys.argv[1]).read_text().strip(), Path(sys.argv[2]).resolve()
    paras = header.split("\n\n")
    have = {p.split("\n")[0][len("License: ") :] for p in paras if p.startswith("License: ")}
    bundled, names = [], set()
    dists = {field(d, "Name").lower(): d for d in metadata.distributions()}
    for key in sorted(dists):
        inside = Path(str(dists[key].locate_file(""))).resolve().is_relative_to(root)
        if key == "gradientd" or not inside:  # covered by Files: *; not in the package
            continue
        text, used = paragraphs(dists[key], root)
        bundled.append(text)
        names |= used
    first_licence = next(i for i, p in enumerate(paras) if p.startswith("License: "))
    paras[first_licence:first_licence] = bundled
    paras.extend(licence_paragraph(n) for n in sorted(names - have))
    sys.stdout.write("\n\n".join(paras) + "\n")


if __name__ == "__main__":
    main()
