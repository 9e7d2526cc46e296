"""``python -m sb3_xdomain.plots``: training curves of a zoo log folder as PNG files, headless."""

import numpy as np
import pytest
from stable_baselines3.common.monitor import ResultsWriter

from sb3_xdomain import plots


def write_monitor(folder, rows, extra_keys=("task", "group")):
    folder.mkdir(parents=True)
    writer = ResultsWriter(str(folder / "0.monitor.csv"), header={"t_start": 0.0, "env_id": "x"},
                           extra_keys=extra_keys)
    for row in rows:
        writer.write_row(row)
    writer.close()


def test_moving_average():
    values = np.array([1.0, 3.0, 5.0, 7.0])
    assert plots._moving_average(values, 2).tolist() == [1.0, 2.0, 4.0, 6.0]
    assert plots._moving_average(values, 10).tolist() == [1.0, 2.0, 3.0, 4.0]


def test_plots_a_zoo_run_per_task_and_per_domain(tmp_path, capsys):
    rows = [{"r": -100.0 + i, "l": 50, "t": float(i), "task": f"{g}-{i % 2}", "group": g}
            for i in range(40) for g in ("SM", "CP")]
    write_monitor(tmp_path / "logs" / "cdpgella" / "xdomain-PaperSuite-v0_1", rows)
    assert plots.main(["--folder", str(tmp_path / "logs"), "--out", str(tmp_path / "png"), "-w", "5"]) == 0
    written = sorted(p.name for p in (tmp_path / "png").iterdir())
    assert written == ["cdpgella-xdomain-PaperSuite-v0_1-domains.png", "cdpgella-xdomain-PaperSuite-v0_1-tasks.png"]
    for name in written:
        data = (tmp_path / "png" / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000  # a drawn figure, not an empty canvas
    assert capsys.readouterr().out.count(".png") == 2


def test_an_empty_folder_or_a_plain_monitor_is_an_error(tmp_path, capsys):
    assert plots.main(["--folder", str(tmp_path)]) == 1
    assert "No Monitor file" in capsys.readouterr().err
    write_monitor(tmp_path / "ppo", [{"r": -1.0, "l": 50, "t": 0.1}], extra_keys=())
    assert plots.main(["--folder", str(tmp_path), "--out", str(tmp_path / "png")]) == 1
    assert "no 'task' and 'group' columns" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        plots.main(["--folder", str(tmp_path), "--window", "0"])
