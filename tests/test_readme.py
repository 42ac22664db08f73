"""The README's "In your own code" example runs as written (its budgets are small)."""

from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def test_the_readme_example_runs(capsys):
    text = (REPO / "README.md").read_text()
    code = text.split("## In your own code", 1)[1].split("```python\n", 1)[1].split("```", 1)[0]
    exec(compile(code, "README.md", "exec"), {})
    assert "CartPole-v1 after 2000 steps: " in capsys.readouterr().out
