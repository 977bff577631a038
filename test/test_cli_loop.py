"""The ``loop`` command: prints the score table; refuses a bad config with exit 2."""
from continuum_control.cli.loop import main


def test_loop_prints_scores(capsys):
    assert main(['--path', 'square', '--set', 'max_steps=120', '--quiet']) == 0
    out = capsys.readouterr().out
    assert 'square' in out and 'deviation mean / rms [mm]' in out and 'QP status' in out


def test_loop_refuses_a_broken_rule(capsys):
    assert main(['--set', 'tau_min=5', '--quiet']) == 2
    err = capsys.readouterr().err
    assert 'tau_min = 5 N' in err and 'tau_min < tau_max' in err
    assert main(['--set', 'nonsense', '--quiet']) == 2
