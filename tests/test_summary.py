"""The summary table (``benchmarks.summary``): computed from the result files, the same in README and docs."""

from pathlib import Path

import pytest
from conftest import fake_result

from benchmarks import summary

REPO = Path(__file__).resolve().parent.parent


def test_the_readme_and_the_index_hold_the_table_the_result_files_give():
    readme, index = (REPO / "README.md").read_text(), (REPO / summary.INDEX).read_text()
    assert summary.paste(readme, summary.table(REPO, "docs/benchmarks/"), "README.md") == readme, (
        "README.md's summary is stale: run python -m benchmarks.summary"
    )
    assert summary.paste(index, summary.table(REPO), str(summary.INDEX)) == index, (
        "docs/benchmarks/README.md's summary is stale: run python -m benchmarks.summary"
    )


def test_rows_give_the_verdict_of_the_interval(tmp_path, monkeypatch):
    results = tmp_path / summary.RESULTS
    finals = {
        ("A-v0", "intsac"): [10.0, 11.0, 12.0],
        ("A-v0", "sac"): [4.0, 5.0, 6.0],  # ahead, as a ratio
        ("B-v0", "intsac"): [-6.0, -5.0, -4.0],
        ("B-v0", "ppo"): [-6.5, -5.0, -3.5],  # tied, a difference
        ("C-v0", "intsac"): [1.0],
        ("C-v0", "sac"): [2.0, 3.0],
    }  # one seed: not measured yet
    finals |= {("B-v0", "random"): [-21.0, -20.0, -19.0], ("B-v0", "oracle"): [-2.5, -2.0, -1.5]}
    for (env, algo), values in finals.items():
        folder = results / {"ppo": "other", "random": "references", "oracle": "references"}.get(algo, "main")
        for seed, final in enumerate(values):
            fake_result(folder, env, algo, seed, final, timesteps=100_000)
    claims = [
        summary.Claim("A", "A-v0", "intsac", "sac", ("main",), "a.md"),
        summary.Claim("B", "B-v0", "intsac", "ppo", ("main", "other"), "../b.md#section", ("references",)),
        summary.Claim("C", "C-v0", "intsac", "sac", ("main",), "c.md"),
    ]
    rows = [summary.claim_row(claim, tmp_path, "docs/benchmarks/") for claim in claims]
    assert rows[0]["verdict"] == "**ahead**" and rows[0]["integer vs baseline [95% CI]"].startswith("ratio 2.20")
    assert rows[0]["budget"] == "1e5" and rows[0]["seeds"] == "3 / 3" and rows[0]["integer's final return"] == "11 ± 1"
    assert rows[1]["verdict"] == "tied" and rows[1]["integer vs baseline [95% CI]"].startswith("+0 [")
    assert rows[1]["task"] == "[B](docs/b.md#section)"
    # normalized: (mean - random's) / (oracle's - random's): intsac (-5 + 20) / 18, ppo the same mean
    normalized = rows[1]["normalized: 0 random, 1 oracle [95% CI]"]
    assert normalized.startswith(f"intsac {15 / 18:.2f} [") and f"; ppo {15 / 18:.2f} [" in normalized
    assert rows[0]["normalized: 0 random, 1 oracle [95% CI]"] == ""  # no references for A
    assert rows[2]["verdict"].startswith("not measured yet") and rows[2]["seeds"] == "1 / 2"

    monkeypatch.setattr(summary, "CLAIMS", claims)
    for name in ("README.md", summary.INDEX):
        (tmp_path / name).write_text(f"intro\n{summary.START}\nold\n{summary.END}\nrest\n")
    with pytest.raises(SystemExit) as stale:
        summary.main(["--root", str(tmp_path), "--check"])
    assert stale.value.code == 1
    summary.main(["--root", str(tmp_path)])
    summary.main(["--root", str(tmp_path), "--check"])  # now current
    text = (tmp_path / "README.md").read_text()
    assert text.startswith("intro\n") and text.endswith("\nrest\n") and "| [A](docs/benchmarks/a.md) | 1e5 |" in text
    (tmp_path / "README.md").write_text("no markers\n")
    with pytest.raises(ValueError, match="README.md has no summary markers"):
        summary.main(["--root", str(tmp_path)])
