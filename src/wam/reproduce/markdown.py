"""The plain ``wam`` commands behind every reproduce target, as the Markdown of docs/reproduce.md."""

from __future__ import annotations

from wam.reproduce.spec import Spec

__all__ = ["BEGIN", "DOCS_WORKERS", "END", "render_commands"]

BEGIN = "<!-- BEGIN wam reproduce --markdown -->"
END = "<!-- END wam reproduce --markdown -->"
# docs/reproduce.md shows the commands for a 16-core host; workers never change a store's bytes.
DOCS_WORKERS = "15"


def render_commands(spec: Spec) -> str:
    """One section per target: its help line and its steps' commands in order, between BEGIN and END."""
    lines = [BEGIN, ""]
    for target in spec.targets.values():
        sentence = f"{target.help[:1].upper()}{target.help[1:]}."
        lines += [f"### `wam reproduce {target.name}`", "", sentence, "", "```bash"]
        lines += [step.command for step in target.steps]
        lines += ["```", ""]
    lines.append(END)
    return "\n".join(lines) + "\n"
