"""Helpers of the CLI tests: a refused command's one error line, a written dataset."""

from __future__ import annotations

from pathlib import Path


def one_error_line(capsys, argv: list[str]) -> str:
    """The one `error:` line of a command that must exit with status 2 (no traceback)."""
    from biggrasp.cli.main import run as cli_run

    capsys.readouterr()
    assert cli_run(argv) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def written_dataset(folder: Path, layout, scenes) -> Path:
    """A dataset of `layout` at `folder` with every shard written from `scenes` (the `labelled` fixture's)."""
    from biggrasp.data import create_dataset, write_shard

    create_dataset(folder, layout)
    for shard in range(layout.num_shards):
        write_shard(folder, shard, [scenes[i] for i in layout.shard_range(shard)])
    return folder
