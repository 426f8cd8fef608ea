"""Every command shown in README.md and docs/*.md is one the project accepts, and every relative link resolves.

Commands are the lines of fenced ``bash`` blocks. ``python -m flona.<module>`` (or ``.venv/bin/python -m ...``)
must name a module that exists; for the Hydra entry points the config is composed with the line's overrides
(``-m`` dropped, ``hydra.*`` keys dropped, ``<placeholders>`` filled with a dummy, a sweep's first value), so an
unknown experiment, group or key fails; options (``--flag``) of the other modules and of
``python benchmarks/<script>.py`` must be ones their source defines; ``make <target>`` must be a Makefile target;
notebooks and scripts named must exist. Markdown links and images with a relative target must point at a file or
folder that exists. Nothing is run.
"""

from __future__ import annotations

import functools
import importlib.util
import re
import shlex
from pathlib import Path

import pytest

from flona.config import compose

REPO = Path(__file__).resolve().parents[1]
DOCS = [REPO / "README.md", *sorted((REPO / "docs").rglob("*.md"))]
HYDRA_ENTRY_POINTS = {"flona.generate": "generate", "flona.train": "train", "flona.evaluate": "evaluate",
                      "flona.study": "study"}
PLACEHOLDER = re.compile(r"<[^<>\n]*>")
FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```", re.S | re.M)
LINK = re.compile(r"!?\[[^\]\n]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
ENV_PREFIX = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*=")
TRAILING_COMMENT = re.compile(r"\s+#\s.*$")
FILE_ARGUMENT = re.compile(r"^(notebooks|benchmarks|docs|tests|src)/\S+\.(ipynb|py|md)$")


@functools.lru_cache(maxsize=None)
def compose_error(config_name: str, overrides: tuple[str, ...]) -> str | None:
    """Why ``compose(config_name, overrides)`` fails, or None (pages repeat commands: each is composed once)."""
    try:
        compose(config_name, list(overrides))
    except Exception as exc:  # noqa: BLE001  (Hydra's composition errors are of several kinds)
        return f"{type(exc).__name__}: {str(exc).splitlines()[0]}"
    return None


def make_targets() -> set[str]:
    text = (REPO / "Makefile").read_text(encoding="utf-8")
    return {m.group(1) for m in re.finditer(r"^([A-Za-z][\w.-]*)\s*:(?!=)", text, re.M)}


def commands(markdown: str) -> list[str]:
    """The command lines of the fenced bash blocks (comments and blank lines left out, continuations joined)."""
    lines = []
    for lang, body in FENCE.findall(markdown):
        if lang not in ("bash", "sh", "shell"):
            continue
        joined = body.replace("\\\n", " ")
        lines += [TRAILING_COMMENT.sub("", line).strip() for line in joined.splitlines()
                  if line.strip() and not line.strip().startswith("#")]
    return lines


def _first_of_sweep(value: str) -> str:
    """``a,b,c`` -> ``a`` (commas inside brackets or quotes belong to one value)."""
    depth, quote = 0, None
    for i, ch in enumerate(value):
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "[{(":
            depth += 1
        elif ch in "]})":
            depth -= 1
        elif ch == "," and depth == 0:
            return value[:i]
    return value


def hydra_overrides(args: list[str]) -> list[str]:
    """The overrides a Hydra entry point's command line gives, as ``compose`` takes them."""
    multirun = "-m" in args or "--multirun" in args
    out = []
    for arg in args:
        if arg in ("-m", "--multirun") or arg.startswith("hydra.") or "=" not in arg:
            continue
        key, value = arg.split("=", 1)
        out.append(f"{key}={_first_of_sweep(value) if multirun else value}")
    return out


def _options_defined(source: Path, args: list[str]) -> list[str]:
    text = source.read_text(encoding="utf-8")
    return [a.split("=")[0] for a in args if a.startswith("--") and f'"{a.split("=")[0]}"' not in text]


def check_command(line: str) -> str | None:
    """What is wrong with one command line, or None."""
    try:
        tokens = shlex.split(PLACEHOLDER.sub("PLACEHOLDER", line), comments=True)
    except ValueError as exc:
        return f"cannot parse: {exc}"
    while tokens and ENV_PREFIX.match(tokens[0]):
        tokens = tokens[1:]
    if not tokens:
        return None
    program, args = tokens[0], tokens[1:]
    for arg in args:
        if FILE_ARGUMENT.match(arg) and not (REPO / arg).exists():
            return f"no file {arg}"
    if program == "make":
        targets = [a for a in args if not a.startswith("-") and "=" not in a]
        unknown = sorted(set(targets) - make_targets())
        return f"no Makefile target {unknown}" if unknown else None
    if Path(program).name not in ("python", "python3"):
        return None  # another tool (tensorboard, ln, jupyter, ...): its files are checked above
    if args[:1] == ["-m"] and len(args) > 1:
        module, rest = args[1], args[2:]
        spec = importlib.util.find_spec(module.split(".")[0]) and importlib.util.find_spec(module)
        if spec is None:
            return f"no module {module}"
        if module in HYDRA_ENTRY_POINTS:
            why = compose_error(HYDRA_ENTRY_POINTS[module], tuple(hydra_overrides(rest)))
            return None if why is None else f"{module} refuses its overrides: {why}"
        if module.startswith("flona") and spec.origin:
            unknown = _options_defined(Path(spec.origin), rest)
            return f"{module} has no option {unknown}" if unknown else None
        return None
    if args and args[0].endswith(".py"):
        script = REPO / args[0]
        if not script.is_file():
            return f"no script {args[0]}"
        unknown = _options_defined(script, args[1:])
        return f"{args[0]} has no option {unknown}" if unknown else None
    return None


def _prose(markdown: str) -> str:
    """The text outside fenced blocks and inline code (where links live)."""
    return re.sub(r"`[^`\n]*`", "", FENCE.sub("", markdown))


def anchors(markdown: str) -> set[str]:
    """The anchors of a page's headings, as GitHub makes them (lower case, punctuation dropped, spaces to
    hyphens, repeats numbered)."""
    seen: dict[str, int] = {}
    for heading in re.findall(r"^#{1,6}\s+(.+?)\s*#*$", FENCE.sub("", markdown), re.M):
        slug = re.sub(r"[^\w\- ]", "", heading.lower()).replace(" ", "-")
        seen[slug] = seen.get(slug, -1) + 1
        if seen[slug]:
            seen[f"{slug}-{seen[slug]}"] = 0
    return set(seen)


def check_links(markdown: str, base: Path) -> list[str]:
    problems = []
    for target in LINK.findall(_prose(markdown)):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):
            continue  # a URL (http:, mailto:)
        path, _, anchor = target.partition("#")
        if path and not (base / path).exists():
            problems.append(f"link to {target}: no such file")
        elif anchor and (not path or path.endswith(".md")):
            page = markdown if not path else (base / path).read_text(encoding="utf-8")
            if anchor not in anchors(page):
                problems.append(f"link to {target}: no heading #{anchor} there")
    return problems


def check_markdown(markdown: str, base: Path) -> list[str]:
    """Every problem of one page: its commands and its links (``base``: the page's folder)."""
    problems = [f"`{line}`: {why}" for line in dict.fromkeys(commands(markdown))
                if (why := check_command(line)) is not None]
    problems += check_links(markdown, base)
    if f"{REPO.parent}/" in markdown:
        problems.append(f"names a path of this machine ({REPO.parent}/...): name it relative to the repository")
    return problems


@pytest.mark.parametrize("page", DOCS, ids=[str(p.relative_to(REPO)) for p in DOCS])
def test_commands_and_links_of_the_docs(page):
    assert check_markdown(page.read_text(encoding="utf-8"), page.parent) == []


def test_readme_names_the_test_command():
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    assert "## Tests" in readme and "make test" in commands(readme.split("## Tests", 1)[1])
    assert {"make run", "make test"} <= set(commands(readme))


def _page(*lines: str, prose: str = "") -> str:
    return "# A page\n\n" + prose + "\n\n```bash\n" + "\n".join(lines) + "\n```\n"


def test_the_checker_accepts_good_commands_and_links(tmp_path):
    (tmp_path / "other.md").write_text("# other\n\n## The `section`, at last\n\n## Section\n\n## Section\n")
    page = _page("python -m flona.train +experiment=loc_gt trainer.max_epochs=2   # a comment",
                 ".venv/bin/python -m flona.evaluate +experiment=loc_gt ckpt_path=<run>/checkpoints/last.ckpt",
                 "python -m flona.train -m +experiment=naive,loc_gt seed=0,1 hydra/launcher=local_parallel",
                 "HYDRA_FULL_ERROR=1 python -m flona.study study=smoke \"study.noise_levels=[0.2,0.4]\"",
                 "python -m flona.report compare RUN_A RUN_B --out x.md", "make test", "make study STUDY=smoke",
                 "python benchmarks/replan_latency.py --ckpt <ckpt> --samples 2", "tensorboard --logdir outputs",
                 prose="See [the other page](other.md#the-section-at-last), [its third](other.md#section-1), "
                        "[the site](https://example.org) and [this page](#a-page).")
    assert check_markdown(page, tmp_path) == []


@pytest.mark.parametrize("line, why", [
    ("python -m flona.train +experiment=loc_gt model.no_such_key=1", "refuses its overrides"),
    ("python -m flona.evaluate +experiment=no_such_experiment", "refuses its overrides"),
    ("python -m flona.generate world=no_such_world", "refuses its overrides"),
    ("python -m flona.train seed=0,1", "refuses its overrides"),  # a sweep without -m
    ("python -m flona.no_such_module", "no module flona.no_such_module"),
    ("python -m flona.report compare A B --no-such-option", "has no option ['--no-such-option']"),
    ("make no_such_target", "no Makefile target ['no_such_target']"),
    ("python benchmarks/no_such_script.py", "no file benchmarks/no_such_script.py"),
    ("python benchmarks/replan_latency.py --no-such-option 3", "has no option ['--no-such-option']"),
    (".venv/bin/jupyter execute notebooks/no_such.ipynb", "no file notebooks/no_such.ipynb"),
])
def test_the_checker_fails_on_a_broken_command(line, why, tmp_path):
    problems = check_markdown(_page(line), tmp_path)
    assert len(problems) == 1 and why in problems[0], problems


def test_the_checker_fails_on_a_broken_link(tmp_path):
    (tmp_path / "figures").mkdir()
    (tmp_path / "other.md").write_text("# Other\n\n## Its part\n")
    page = _page("make test", prose="A [missing page](missing.md), ![a missing figure](figures/nope.png), "
                                    "[one in a folder above](../nowhere/x.md#part), "
                                    "[a missing heading](other.md#part), [one here](#nowhere); "
                                    "`[not a link](code.md)`, [fine](other.md#its-part).")
    assert check_markdown(page, tmp_path) == ["link to missing.md: no such file",
                                              "link to figures/nope.png: no such file",
                                              "link to ../nowhere/x.md#part: no such file",
                                              "link to other.md#part: no heading #part there",
                                              "link to #nowhere: no heading #nowhere there"]


def test_the_checker_fails_on_a_path_of_this_machine(tmp_path):
    page = _page("make test", prose=f"Run dirs under `{REPO.parent}/studyrun/outputs/study/quick/jobs`.")
    assert check_markdown(page, tmp_path) == [f"names a path of this machine ({REPO.parent}/...): name it relative "
                                              "to the repository"]
