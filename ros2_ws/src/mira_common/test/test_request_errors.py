from mira_common.request_errors import unexpected_failure


class ListLogger:
    def __init__(self) -> None:
        self.errors: list[str] = []

    def error(self, message: str) -> None:
        self.errors.append(message)


def test_unexpected_failure_logs_the_traceback_and_answers_one_line():
    logger = ListLogger()
    try:
        [][1]
    except IndexError as exc:
        message = unexpected_failure(logger, "render", exc)
    assert message.startswith("render failed: IndexError: list index out of range")
    assert "\n" not in message
    assert len(logger.errors) == 1 and "Traceback" in logger.errors[0] and "[][1]" in logger.errors[0]
