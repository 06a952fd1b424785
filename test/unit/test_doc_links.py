"""Every relative link of the README and doc/ leads to a file that exists, and to a heading that exists."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DOCUMENTS = [ROOT / "README.md", ROOT / "CHANGELOG.md", *sorted((ROOT / "doc").glob("*.md"))]
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
FENCE = re.compile(r"^```.*?^```", re.DOTALL | re.MULTILINE)


def slug(heading):
    """The anchor GitHub gives a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[`*]", "", heading.strip().lower())
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(path):
    text = FENCE.sub("", path.read_text())
    return {slug(line.lstrip("#")) for line in text.splitlines() if re.match(r"#{1,6} ", line)}


def links(path):
    return LINK.findall(FENCE.sub("", path.read_text()))


def test_slug_is_githubs():
    assert slug("## 11. Options for a real rig, and what each keeps of the Lyapunov argument".lstrip("#")) == (
        "11-options-for-a-real-rig-and-what-each-keeps-of-the-lyapunov-argument"
    )
    assert slug(" `fjr sweep`: the stability region") == "fjr-sweep-the-stability-region"
    assert slug(" joint_states and joint_commands") == "joint_states-and-joint_commands"


def test_the_documents_link_to_each_other():
    # A scan that finds nothing would pass the test below vacuously.
    assert len(DOCUMENTS) >= 6
    found = {target.split("#")[0] for target in links(ROOT / "README.md")}
    assert {"doc/control-law.md", "doc/interfaces.md", "doc/benchmarks.md"} <= found


def test_every_relative_link_resolves():
    broken = []
    for document in DOCUMENTS:
        for target in links(document):
            if re.match(r"[a-z]+:", target):
                continue  # http:, https:, mailto: are not checked here
            path_part, _, anchor = target.partition("#")
            path = (document.parent / path_part).resolve() if path_part else document
            if not path.exists():
                broken.append(f"{document.relative_to(ROOT)}: {target} (no such file)")
            elif anchor and path.suffix == ".md" and anchor not in anchors(path):
                broken.append(f"{document.relative_to(ROOT)}: {target} (no such heading)")
    assert not broken, "\n".join(broken)
