"""The TaMMa policy's own failure: a task that cannot be done as asked."""


class TaskAborted(RuntimeError):
    """The task cannot be done as asked (unknown or ambiguous object, bad scan...): the robot stays
    where it is and the report says why."""


class NotInScan(TaskAborted):
    """The query found nothing the instruction names among what the scan showed; ``query`` is the
    ``perception.query.ObjectQuery`` that found nothing (a search may still find it)."""

    def __init__(self, message: str, query=None):
        super().__init__(message)
        self.query = query
