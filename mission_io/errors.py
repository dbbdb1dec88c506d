"""The exception of mission_io: names the file, the place in it and what was expected."""


class MissionFormatError(Exception):
    """A mission file or mission that cannot be used."""

    def __init__(self, source: str, where: str | None, what: str):
        self.source, self.where = str(source), where
        super().__init__(f"{self.source}: {where}: {what}" if where else f"{self.source}: {what}")
