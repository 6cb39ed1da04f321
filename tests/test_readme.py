"""Every example in README.md runs as written, on the CPU, at the sizes the README gives.

The rule, by the fence's language (every fenced block must name one):

- ```python: a complete program. Each runs as its own process (``python block.py``) in a fresh empty temporary
  folder, on the CPU (no CUDA device visible), with the checkout importable. It must not contain a literal
  ``...`` (Ellipsis would hide a placeholder) and must exit 0.
- ```bash: commands a user types. Each block runs in a fresh empty temporary folder, its commands one after
  another (a line ending in a backslash continues the command; comments and blank lines are skipped), and
  every command must exit 0. A block is self-contained: it makes the files its later commands read. The
  checkout's ``warp-cloth`` (``python -m warp_cloth.cli``) and ``python`` come first on PATH, so this works
  in a dev checkout that is not installed as in CI where it is.
- ```console (install lines, commands that need a GPU, a Ray cluster or a source checkout's benchmarks),
  ```text (output) and ```toml (file fragments) are shown, not run.
- A ```text block right after a ```python block (nothing but blank lines between) is that program's output and
  is checked against what it printed: line for line, the words equal and every number within
  ``SHOWN_RTOL`` (a duration in seconds may differ freely: machines differ). A line ``...`` alone skips any
  number of printed lines.

Nothing is skipped: a block that cannot run on a CPU-only machine in seconds belongs in ```console. The test
finds blocks anew on every run, so a new example is tested the moment it is added.
"""

import io
import itertools
import os
import re
import subprocess
import sys
import time
import tokenize
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
RUN = {"python", "bash"}
SHOWN = {"console", "text", "toml"}
TIMEOUT_S = 120  # one block; the README's examples take seconds
SHOWN_RTOL = 0.05  # shown numbers against printed ones: float rounding and libm differences, not a new result


@dataclass(frozen=True)
class Block:
    language: str
    code: str
    line: int  # README line of the opening fence
    heading: str  # the nearest heading above it

    @property
    def name(self) -> str:
        first = next((t.strip() for t in self.code.splitlines() if t.strip()), "")
        return f"README.md:{self.line} ({self.heading}) `{first[:60]}`"


def readme_blocks(text: str) -> list:
    """Every fenced block of ``text``, dedented by its fence's indentation (blocks inside list items)."""
    blocks, heading, fence = [], "top", None
    for number, line in enumerate(text.splitlines(), 1):
        stripped = line.strip()
        if fence is None:
            if stripped.startswith("```"):
                fence = (number, stripped[3:].strip(), len(line) - len(line.lstrip()), [])
            elif line.startswith("#"):
                heading = line.lstrip("#").strip()
        elif stripped == "```":
            start, language, indent, lines = fence
            code = "\n".join(t[indent:] if t[:indent].strip() == "" else t.lstrip() for t in lines)
            blocks.append(Block(language, code + "\n", start, heading))
            fence = None
        else:
            fence[3].append(line)
    assert fence is None, f"README.md:{fence[0]}: a fence is never closed"
    return blocks


BLOCKS = readme_blocks(README.read_text())


def blocks_of(language: str) -> list:
    return [pytest.param(b, id=f"line{b.line}") for b in BLOCKS if b.language == language]


def bash_commands(code: str) -> list:
    """The block's commands: continuation lines joined, blank and comment-only lines dropped."""
    commands, pending = [], ""
    for line in code.splitlines():
        if line.rstrip().endswith("\\"):
            pending += line.rstrip()[:-1] + " "
            continue
        command = (pending + line).strip()
        pending = ""
        if command and not command.startswith("#"):
            commands.append(command)
    return commands


def cpu_env(folder: Path) -> tuple:
    """The environment of a pasted example: the checkout importable, `warp-cloth` and `python` first on PATH,
    no GPU visible; and an empty working folder inside ``folder``."""
    shims = folder / "bin"
    shims.mkdir()
    shim = shims / "warp-cloth"
    shim.write_text(f'#!/bin/sh\nexec "{sys.executable}" -m warp_cloth.cli "$@"\n')
    shim.chmod(0o755)
    (shims / "python").symlink_to(sys.executable)
    env = dict(os.environ)
    env["PATH"] = os.pathsep.join([str(shims), str(Path(sys.executable).parent), env.get("PATH", "")])
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    env["CUDA_VISIBLE_DEVICES"] = ""  # the CPU machine a newcomer has; wc.default_device() gives "cpu"
    env.pop("RAY_ADDRESS", None)
    work = folder / "work"
    work.mkdir()
    return env, work


def run_block(block: Block, folder: Path) -> tuple:
    """Run one block in a fresh folder: (None when it ran, else what failed and its output's tail; its stdout)."""
    env, work = cpu_env(folder)
    if block.language == "python":
        (work / "example.py").write_text(block.code)
        steps = [("the program", [sys.executable, "example.py"])]
    else:
        steps = [(f"`{command}`", ["bash", "-c", command]) for command in bash_commands(block.code)]
    printed = ""
    for what, argv in steps:
        start = time.perf_counter()
        try:
            proc = subprocess.run(argv, cwd=work, env=env, capture_output=True, text=True, timeout=TIMEOUT_S)
        except subprocess.TimeoutExpired:
            return f"{block.name}: {what} ran over {TIMEOUT_S} s", printed
        printed += proc.stdout
        if proc.returncode != 0:
            output = (proc.stdout + proc.stderr)[-3000:]
            return (f"{block.name}: {what} exited {proc.returncode} after {time.perf_counter() - start:.1f} s:\n"
                    f"{output}", printed)
    return None, printed


NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
SECONDS = re.compile(r"\s*s\b")


def line_mismatch(shown: str, printed: str) -> str | None:
    """None when ``printed`` is ``shown`` up to number tolerance, else why not. Words and spacing outside
    numbers must be equal (runs of spaces count as one: column widths follow the numbers); a number followed
    by `` s`` is a duration and may take any value."""
    shown_numbers, printed_numbers = NUMBER.findall(shown), NUMBER.findall(printed)
    shown_words, printed_words = NUMBER.split(shown), NUMBER.split(printed)
    if [" ".join(w.split()) for w in shown_words] != [" ".join(w.split()) for w in printed_words]:
        return "the words differ"
    durations = [bool(SECONDS.match(after)) for after in shown_words[1:]]
    for a, b, duration in zip(shown_numbers, printed_numbers, durations, strict=True):  # equal words: equal counts
        if not duration and abs(float(a) - float(b)) > SHOWN_RTOL * max(abs(float(a)), abs(float(b))):
            return f"{a} is shown, {b} was printed"
    return None


def output_mismatch(shown: str, printed: str) -> str | None:
    """None when every shown line matches a printed one in order (a ``...`` line skips printed lines and
    nothing else is skipped), else the first line that does not."""
    lines = [t for t in printed.splitlines() if t.strip()]
    at, skipping = 0, False
    for want in (t for t in shown.splitlines() if t.strip()):
        if want.strip() == "...":
            skipping = True
            continue
        while at < len(lines) and skipping and line_mismatch(want, lines[at]):
            at += 1
        if at >= len(lines):
            return f"`{want.strip()}` is shown but not printed"
        why = line_mismatch(want, lines[at])
        if why:
            return f"`{want.strip()}` is shown, `{lines[at].strip()}` was printed: {why}"
        at, skipping = at + 1, False
    if at < len(lines) and not skipping:
        return f"`{lines[at].strip()}` is printed but not shown (end the block with a `...` line if that is meant)"
    return None


def shown_outputs() -> list:
    """(program, its shown output): each ```text block whose previous README lines up to a ```python block are
    blank."""
    text = README.read_text().splitlines()
    pairs = []
    for program, shown in itertools.pairwise(BLOCKS):
        end = program.line + program.code.count("\n") + 1  # the line after the closing fence
        if (program.language, shown.language) == ("python", "text") and \
                not any(t.strip() for t in text[end:shown.line - 1]):
            pairs.append(pytest.param(program, shown, id=f"line{shown.line}"))
    return pairs


@pytest.fixture(scope="module")
def block_runs(request, tmp_path_factory) -> dict:
    """Every selected block started at once, as many at a time as there are CPU cores (each example is one
    single-threaded Warp process); the slow ones (a Ray cluster's start) first. Block -> Future."""
    selected = [item.callspec.params["block"] for item in request.session.items
                if hasattr(item, "callspec") and isinstance(item.callspec.params.get("block"), Block)]
    selected.sort(key=lambda b: "ray" not in b.code)
    pool = ThreadPoolExecutor(max_workers=max(1, min(4, os.cpu_count() or 1)))
    runs = {b: pool.submit(run_block, b, tmp_path_factory.mktemp(f"readme{b.line}")) for b in selected}
    yield runs
    pool.shutdown(wait=True, cancel_futures=True)


def test_every_block_names_a_known_language():
    unknown = [f"README.md:{b.line} ```{b.language}" for b in BLOCKS if b.language not in RUN | SHOWN]
    assert not unknown, f"fences must be one of {sorted(RUN | SHOWN)} (see tests/test_readme.py): {unknown}"
    assert [b for b in BLOCKS if b.language == "python"] and [b for b in BLOCKS if b.language == "bash"]


@pytest.mark.parametrize("block", blocks_of("python"))
def test_python_block_runs(block, block_runs):
    tokens = tokenize.generate_tokens(io.StringIO(block.code).readline)
    assert not [t for t in tokens if t.type == tokenize.OP and t.string == "..."], \
        f"{block.name}: a literal `...` is a placeholder, not a program"
    failure, _ = block_runs[block].result()
    assert failure is None, failure


@pytest.mark.parametrize("block", blocks_of("bash"))
def test_bash_block_runs(block, block_runs):
    assert bash_commands(block.code), f"{block.name}: a bash block without a command"
    failure, _ = block_runs[block].result()
    assert failure is None, failure


@pytest.mark.parametrize(("block", "shown"), shown_outputs())
def test_shown_output_is_what_the_program_prints(block, shown, block_runs):
    failure, printed = block_runs[block].result()
    assert failure is None, failure
    why = output_mismatch(shown.code, printed)
    assert why is None, f"README.md:{shown.line}, the output shown for {block.name}: {why}"


def test_the_output_check_tolerates_rounding_and_durations_but_not_new_results():
    assert output_mismatch("loss 1.000e-03 in 9.4 s\n", "loss 1.02e-03 in 31.0 s\n") is None
    assert "1.2e-03 was printed" in output_mismatch("loss 1.0e-03 in 9.4 s\n", "loss 1.2e-03 in 9.4 s\n")
    assert "the words differ" in output_mismatch("success: [ True]\n", "success: [False]\n")
    assert output_mismatch("rank  a\n...\nend 2\n", "rank a\nx 1\ny 2\nend 2\n") is None
    assert "printed but not shown" in output_mismatch("rank a\n", "rank a\nmore\n")
    assert "shown but not printed" in output_mismatch("a\nb\n", "a\n")


def test_the_extractor_reads_indented_blocks_continuations_and_headings():
    text = ("# A\n\n## B\n\n- item:\n\n  ```python\n  import os\n    x = 1\n  ```\n\n"
            "```bash\nls \\\n  -l  # c\n# only\n\necho\n```\n")
    python, bash = readme_blocks(text)
    assert (python.language, python.heading, python.line, python.code) == ("python", "B", 7, "import os\n  x = 1\n")
    assert bash_commands(bash.code) == ["ls    -l  # c", "echo"]
    assert re.search(r"README.md:12 \(B\) `ls", bash.name)
