"""Shared checks of the command line's refusals: exit status, one error line, no traceback."""
import logging

from smartbsp.cli import main


def errors_of(caplog):
    return [r.getMessage() for r in caplog.records if r.levelno >= logging.ERROR]


def assert_refused(caplog, capsys, argv, *fragments, status=2):
    """`smartbsp ARGV` exits `status` with exactly one one-line error holding every fragment, and
    prints no traceback. Returns the error line."""
    assert main([str(a) for a in argv]) == status
    errors = errors_of(caplog)
    assert len(errors) == 1 and "\n" not in errors[0], errors
    for fragment in fragments:
        assert fragment in errors[0], errors[0]
    out = capsys.readouterr()
    assert "Traceback" not in out.out + out.err + caplog.text
    return errors[0]
