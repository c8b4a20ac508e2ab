"""The package's one exception type: a user-facing, one-line message."""


class DrsError(Exception):
    """Bad input or an impossible request; the CLI prints it as one line and exits 1."""

    def within(self, where: str) -> "DrsError":
        """The same error said of `where` (a file, an estimate): 'where: message'."""
        return type(self)(f"{where}: {self}")


class LogFormatError(DrsError):
    """A walking log that breaks its format (docs/formats.md); the message names file, row and column."""


class SettingError(DrsError):
    """A setting whose value cannot work, named as the library names it ('FilterConfig.contacts'); the command
    line names the flag that sets it instead (cli.FLAG_OF)."""

    def __init__(self, setting: str, message: str, value: str | None = None, where: str = ""):
        self.setting, self.message, self.value, self.where = setting, message, value, where
        super().__init__(self.named(setting))

    def named(self, name: str) -> str:
        """The message with the setting called `name` (a flag, on the command line)."""
        head = f"{self.where}: " if self.where else ""
        return head + (f"{name} {self.value}: {self.message}" if self.value is not None else f"{name}: {self.message}")

    def within(self, where: str) -> "SettingError":
        return SettingError(self.setting, self.message, self.value, f"{where}: {self.where}" if self.where else where)
