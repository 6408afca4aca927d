"""In-process calls of the command lines (lsdem.cli.main, shtools.cli.main) for the tests."""

import pytest


def call_main(capsys, program, main, args):
    """``main(ARGS)`` of ``program``'s command line, in-process; returns (exit status, stdout, stderr).

    argparse reports bad options by SystemExit; any other exception escaping main() would be a
    traceback for the user, so it fails the test here.
    """
    argv = [str(a) for a in args]
    capsys.readouterr()  # drop anything printed before
    try:
        status = main(argv)
    except SystemExit as stop:
        status = stop.code
    except BaseException as error:  # noqa: BLE001 - a traceback for the user is the failure tested for
        captured = capsys.readouterr()
        pytest.fail(f"{program} {' '.join(argv)} raised {type(error).__name__}: {error} (the user would see a "
                    f"traceback); stderr so far: {captured.err!r}")
    captured = capsys.readouterr()
    return status, captured.out, captured.err
