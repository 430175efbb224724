"""summary.html of a declutter run: its images are the run folder's files, its text is escaped, it lists every failure,
and it renders in headless Chromium with every image loaded (skipped where /usr/bin/chromium is not installed)."""
from __future__ import annotations

import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

import numpy as np
import pytest

from graspseg_ros.tasks.declutter.figures import save_attempt_images
from graspseg_ros.tasks.declutter.html_report import failure_anchor, table_html
from graspseg_ros.tasks.declutter.records import AttemptRecord, EpisodeRecord
from graspseg_ros.tasks.declutter.report import write_run_folder

CHROMIUM = "/usr/bin/chromium"
EVIL = '<b>mug</b> & "cup"'  # text that must come out escaped


class _Page(HTMLParser):
    """The tags of a page: every (tag, attrs) and the text."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.tags: list[tuple[str, dict[str, str]]] = []
        self.text: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append((tag, {k: v or "" for k, v in attrs}))

    def handle_data(self, data: str) -> None:
        self.text.append(data)

    def attr(self, tag: str, name: str) -> list[str]:
        return [a[name] for t, a in self.tags if t == tag and name in a]


def _parse(path: Path) -> _Page:
    page = _Page()
    page.feed(path.read_text(encoding="utf-8"))
    return page


def _run(folder: Path) -> tuple[list[EpisodeRecord], list[AttemptRecord]]:
    """2 episodes, 9 attempts, 4 failures (one of them with an image that is not on disk, one without images)."""
    attempts = []
    for episode, count in ((1, 6), (2, 3)):
        for n in range(1, count + 1):
            ok = n % 2 == 1
            att = AttemptRecord(episode, n, instance_id=n, object_name=EVIL if n == 2 else f"obj{n}",
                                grasp_quality=0.7, success=ok, failure_reason="" if ok else "slip_while_carrying",
                                message="" if ok else "lost it <here> & there", wall_time_s=5.0,
                                stage_times_s={"capture": 0.5, "execution": 3.0}, objects_on_table_before=6 - n,
                                objects_on_table_after=6 - n - ok)
            image = np.zeros((48, 64, 3), np.uint8)
            image[..., 1 if ok else 0] = 40 * n
            att.images = save_attempt_images(folder, episode, n, {"depth": image, "chosen_grasp": image[::-1]})
            attempts.append(att)
    attempts[3].images["seg_overlay"] = "attempts/not_on_disk.png"  # episode 1 attempt 4, failed
    attempts[7].images = {}  # episode 2 attempt 2, failed, saved no images
    episodes = [EpisodeRecord(1, {"seed": 1}, objects_present=6, objects_removed=3, attempts=6, successes=3,
                              stop_reason="table_clear", wall_time_s=30.0),
                EpisodeRecord(2, {"seed": 2}, objects_present=4, objects_removed=2, attempts=3, successes=2,
                              stop_reason="no_grasp", wall_time_s=15.0, message=EVIL)]
    return episodes, attempts


@pytest.fixture
def run_folder(tmp_path) -> tuple[Path, list[EpisodeRecord], list[AttemptRecord]]:
    episodes, attempts = _run(tmp_path)
    with pytest.warns(RuntimeWarning, match="not_on_disk"):  # the contact sheet skips the missing image
        write_run_folder(tmp_path, episodes, attempts, title=f"run of {EVIL}")
    return tmp_path, episodes, attempts


def test_summary_html_images_are_the_run_folders_files(run_folder) -> None:
    folder, _, attempts = run_folder
    page = _parse(folder / "summary.html")
    srcs = page.attr("img", "src")
    assert srcs, "no images on the page"
    for src in srcs:
        assert not urlsplit(src).scheme and not src.startswith("/"), src  # relative, no external resources
        assert (folder / unquote(src)).is_file(), src
    for href in page.attr("a", "href"):
        assert not urlsplit(href).scheme and (folder / unquote(href.split("#")[0])).is_file(), href
    assert not [t for t, _ in page.tags if t in ("script", "link", "iframe", "object")]  # no JS, nothing fetched
    assert {"success_per_attempt.png", "stage_times.png", "contact_sheets/episode_01.png",
            "contact_sheets/episode_02.png"} <= set(srcs)
    failed = [a for a in attempts if not a.success]
    for att in failed:  # every failed attempt's images that are on disk are shown
        assert {rel for rel in att.images.values() if (folder / rel).is_file()} <= set(srcs), att.attempt
    assert "attempts/not_on_disk.png" not in srcs
    assert "image attempts/not_on_disk.png is missing" in "".join(page.text)
    shown = {src for src in srcs if src.startswith("attempts/")}
    assert shown == {rel for a in failed for rel in a.images.values() if (folder / rel).is_file()}  # failures only


def test_summary_html_lists_every_failure_with_its_reason(run_folder) -> None:
    folder, _, attempts = run_folder
    page = _parse(folder / "summary.html")
    ids = page.attr("div", "id")
    failed = [a for a in attempts if not a.success]
    assert len(failed) == 4
    assert [i for i in ids if i.startswith("fail-")] == [failure_anchor(a) for a in failed]
    text = "".join(page.text)
    assert "Failures (4 of 9 attempts)" in text
    for att in failed:
        name = att.object_name
        assert f"Episode {att.episode}, attempt {att.attempt}: {name} (id {att.instance_id}): slip_while_carrying" \
            in text
    assert text.count("message: lost it <here> & there") == 4
    assert "(this attempt saved no images)" in text  # episode 2 attempt 2


def test_summary_html_escapes_text_and_says_what_summary_md_says(run_folder) -> None:
    folder, _, _ = run_folder
    raw = (folder / "summary.html").read_text(encoding="utf-8")
    assert "<b>mug</b>" not in raw and "&lt;b&gt;mug&lt;/b&gt; &amp; &quot;cup&quot;" in raw
    assert "<here>" not in raw and "lost it &lt;here&gt; &amp; there" in raw
    page = _parse(folder / "summary.html")
    text = "".join(page.text)
    assert f"run of {EVIL}" in text  # the title, as text
    assert "55.6 %" in text and "GSR: 5 of 9 grasps held" in text  # 5 / 9
    assert "50.0 %" in text and "DR: 5 of 10 objects cleared" in text
    assert "Stop reasons: no_grasp (1), table_clear (1)" in text
    md = (folder / "summary.md").read_text(encoding="utf-8")
    assert "| GSR % | 55.6 |" in md and "| DR % (pooled) | 50.0 |" in md
    md_rows = [ln for ln in md.splitlines() if ln.startswith("| ")]  # the tables' rows, headers included
    assert len(md_rows) == (1 + 19) + (1 + 2) + (1 + 9)  # metrics, episodes, attempts: header and rows
    assert raw.count("<tr>") == len(md_rows)  # the page has every row of summary.md's tables


def test_table_html_keeps_each_cell_whole_and_escaped() -> None:
    out = table_html((("a", "b"), [("x | y", "<z>")]))
    assert out == ("<table>\n<tr><th>a</th><th>b</th></tr>\n<tr><td>x | y</td><td>&lt;z&gt;</td></tr>\n</table>")
    assert table_html((("a", "b"), [])) == ""


def test_empty_run_has_a_page_too(tmp_path) -> None:
    write_run_folder(tmp_path, [], [])
    page = _parse(tmp_path / "summary.html")
    assert set(page.attr("img", "src")) == {"success_per_attempt.png", "stage_times.png"}
    assert "Failures (0 of 0 attempts)" in "".join(page.text)


_CHECK = """<pre id="render-check">not run</pre>
<script>
window.addEventListener('load', function () {
  var lines = [];
  for (var i = 0; i < document.images.length; i++) {
    var img = document.images[i];
    lines.push((img.complete && img.naturalWidth > 0 ? 'OK ' : 'BROKEN ') + img.getAttribute('src'));
  }
  document.getElementById('render-check').textContent = 'images ' + document.images.length + '\\n' + lines.join('\\n');
});
</script>
"""


@pytest.mark.skipif(not Path(CHROMIUM).is_file(), reason=f"{CHROMIUM} is not installed (Debian: apt-get install "
                    "chromium; .ci/run installs it): the HTML render test needs a browser")
def test_summary_html_renders_in_headless_chromium_with_every_image(run_folder) -> None:
    folder, _, _ = run_folder
    html = (folder / "summary.html").read_text(encoding="utf-8")
    expected = _parse(folder / "summary.html").attr("img", "src")
    # a test-only copy with a check that runs after the load event, and one image that must not load (the control)
    check = html.replace("</body>", '<img src="attempts/control_not_there.png" alt="control">\n' + _CHECK
                         + "</body>")
    (folder / "render_check.html").write_text(check, encoding="utf-8")
    profile = folder / "chromium-profile"
    command = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
               "--disable-background-networking", "--disable-component-update", "--disable-sync",
               "--disable-dev-shm-usage", f"--user-data-dir={profile}", "--virtual-time-budget=10000",
               "--dump-dom", (folder / "render_check.html").as_uri()]
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=120)
    except subprocess.TimeoutExpired:
        pytest.fail("headless chromium did not render summary.html within 120 s")
    finally:
        shutil.rmtree(profile, ignore_errors=True)
    match = re.search(r'<pre id="render-check">(.*?)</pre>', done.stdout, re.S)
    assert match, f"no DOM came back (rc {done.returncode}): {done.stderr[-2000:]}"
    lines = match.group(1).strip().splitlines()
    assert lines[0] == f"images {len(expected) + 1}", lines
    results = dict(reversed(line.split(" ", 1)) for line in lines[1:])
    assert results.pop("attempts/control_not_there.png") == "BROKEN"  # the check sees an image that did not load
    broken = sorted(src for src, state in results.items() if state != "OK")
    assert not broken, f"images that did not load in chromium: {broken}"
    assert sorted(results) == sorted(set(expected))
