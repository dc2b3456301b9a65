"""Every exception and warning whose message is meant for the user (the CLI prints it on one line,
without a traceback).  The modules that raise them re-export them under their old names.

Hierarchy::

    UserError (RuntimeError)            bad input or a failed external step; says what and where
        ValidationError (+ ValueError)  a value outside its allowed range (pygrind.validation.check)
            ConfigError                 a field of the operating condition or sweep file
            BreakageParameterError      a material / breakage parameter
            AustinError                 an argument of Austin's scale-up relations
            SpecError                   a kinetics / liberate spec entry
        EngineError                     LIGGGHTS (or the launcher) failed
        ExtractError                    the run folder or dump does not fit the energy extractor
        EnergyDataError                 a run folder has no usable energy.h5
            EnergyFileError             energy.h5 unreadable, of an unknown schema, or malformed
        GrindStateError                 a grind folder's state.json is unreadable or foreign
        RunFolderBusy                   a run folder is in use by a running pygrind (run.lock)
    DumpFormatError (ValueError)        malformed LIGGGHTS dump text (file and line named)
    MassBalanceError (RuntimeError)     a regeneration's mass ledger does not close (a bug)
    ConvergenceWarning (UserWarning)    the headline S drifts between half the window and all of it
"""


class UserError(RuntimeError):
    """Bad input or a failed external step; the message says what and where."""


class ValidationError(UserError, ValueError):
    """A value is of the wrong kind or outside its allowed range; the message names the field,
    the value and what is allowed."""


class ConfigError(ValidationError):
    """A configuration field is unknown, of the wrong type or out of range."""


class BreakageParameterError(ValidationError):
    """An impossible breakage parameter; the message names it, its value and the allowed range."""


class AustinError(ValidationError):
    """An argument of Austin's relations is outside the range where they are defined."""


class SpecError(ValidationError):
    """An entry of a kinetics or liberate spec is missing, unknown or out of range."""


class EngineError(UserError):
    """LIGGGHTS (or the launcher) failed; the message quotes its ERROR line and the log path."""


class RunFolderBusy(UserError):
    """The folder is in use by a running pygrind (its run.lock names a live process)."""


class ExtractError(UserError):
    """The run folder lacks what the extractor needs, or the dump does not match its column map."""


class EnergyDataError(UserError):
    """A run folder has no (complete) energy data."""


class EnergyFileError(EnergyDataError):
    """energy.h5 cannot be read: truncated, of an unknown schema version, a dataset or attribute
    missing, a column short or of the wrong dtype.  The message names the file and the fault."""


class GrindStateError(UserError):
    """A grind folder's state.json is unreadable or of another format."""


class DumpFormatError(ValueError):
    """Malformed dump text; the message names the file and the 1-based line."""


class MassBalanceError(RuntimeError):
    """The mass ledger of a regeneration does not close (a bug, never a user error)."""


class ConvergenceWarning(UserWarning):
    """The headline S moves by more than DRIFT_LIMIT between half the window and the whole."""
