"""A gait's settings written into a figure file as its `[gaits.NAME]` table (`poda tune`), the rest
of the file as it was — comments, order, layout (tomlkit edits the document, not a dict).

The table keeps its `name`, `base`, `phase` and `source` and its comments; its timing becomes the
settings' (`duty`, `period_s`, `stroke_m`, and the step's `step_height_m`, `step_lift`, `step_land`):
timing keys that would over-determine them (`support_s`, `transfer_s`, `speed_mps`,
`leg_speed_mps`, `transfer_arclength_m`, eq. 7–8) are removed. A gait the file has no table for gets
one, `base = "NAME"` (the library gait's phases). The new text is loaded as a figure before anything
is written; the file is replaced atomically, its previous content kept as `FILE.bak`. A shipped figure
(the installed package's) is never written: the tuned figure goes to a copy (`--out`).
"""

from __future__ import annotations

from pathlib import Path

from ..config.schema import Source
from ..config.tomledit import trailing
from ..errors import PodaError
from ..figure.loader import figure_from_source, resolve_figure, shipped_figures
from ..figure.model import Figure
from ..files import write_text, write_with_backup

#: the timing keys a written table drops (the settings determine them: eq. 7–8)
DERIVED_KEYS = ("support_s", "transfer_s", "speed_mps", "leg_speed_mps", "transfer_arclength_m")
#: significant digits of a written setting
DIGITS = 4


def is_shipped(path: str | Path) -> bool:
    """Whether `path` is one of the installed package's shipped figures."""
    here = Path(path).resolve()
    return any(here == p.resolve() for p in shipped_figures())


def writable_target(figure_arg: str, out: str | None) -> tuple[Path, Path]:
    """(the figure file read, the file written): `out` when given, else the figure file itself —
    refused (one line, before any search) for a shipped figure, as `poda calibrate` refuses a shipped
    rig."""
    src = resolve_figure(figure_arg)
    if out is not None:
        return src, Path(out)
    if is_shipped(src):
        raise PodaError(f"{src.stem} is a shipped figure: give --out FILE.toml (a copy of it with the tuned "
                        f"gait), or copy {src} beside your project and tune the copy")
    return src, src


def conflicts(figure: Figure) -> str | None:
    """Why a [gaits.NAME] period would not take effect in `figure` ([locomotion]'s period_s or
    speed_mps applies to every gait), or None."""
    loc = figure.locomotion
    for key, value in (("period_s", loc.period_s), ("speed_mps", loc.speed_mps)):
        if value is not None:
            return (f"{figure.source}: [locomotion] {key} = {value:g} overrides every gait's period; move it "
                    f"into [gaits.NAME] tables so that a tuned [gaits.{{gait}}] takes effect")
    return None


def with_gait(text: str, gait: str, settings: dict[str, float], base: str | None, comment: str) -> str:
    """The figure file `text` with its [gaits.`gait`] table set to `settings` (module doc); `base`
    the library gait a new table is based on (None: the figure has the table); `comment` the
    table header's comment. The comments and blank lines that trail a table (they lead into the
    next one) stay at the end of what was there: after the new keys, after a new table."""
    import tomlkit
    from tomlkit.exceptions import TOMLKitError
    try:
        doc = tomlkit.parse(text)
    except TOMLKitError as e:
        raise PodaError(f"cannot edit the figure file: {e}") from None
    if "gaits" not in doc:
        doc.add(tomlkit.nl())
        doc.add("gaits", tomlkit.table(is_super_table=True))
    gaits = doc["gaits"]
    if gait in gaits:
        table = gaits[gait]
        tail = trailing(table)
    else:
        last = list(gaits.keys())[-1:]
        tail = trailing(gaits[last[0]]) if last else []
        if last and not tail:
            gaits[last[0]].add(tomlkit.nl())
        table = tomlkit.table()
        if base is not None:
            table.add("base", base)
        gaits.add(gait, table)
    for key in DERIVED_KEYS:
        if key in table:
            del table[key]
    table.comment(comment)
    for key, value in rounded(settings).items():
        table[key] = value
    table.value.body.extend(tail)
    return tomlkit.dumps(doc)


def rounded(settings: dict[str, float]) -> dict[str, float]:
    """The settings as `with_gait` writes them."""
    return {k: float(f"{v:.{DIGITS}g}") for k, v in settings.items()}


def write_gait(source: Path, target: Path, gait: str, settings: dict[str, float], base: str | None,
               comment: str) -> Path:
    """Write the figure `source` with [gaits.`gait`] set to `settings` to `target` (`source` itself:
    with a backup; another file: a new file, never over an existing one), after loading the new text as a
    figure (a problem in it is the program's: nothing is written)."""
    text = with_gait(source.read_text(encoding="utf-8"), gait, settings, base, comment)
    figure_from_source(Source.parse(text, str(target)))
    if target.resolve() == source.resolve():
        return write_with_backup(target, text, "figure file")
    return write_text(target, text, False, "--out")
