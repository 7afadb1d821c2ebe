"""Errors the CLI turns into one-line messages and documented exit codes."""

from __future__ import annotations

#: Exit codes of the `pvi-cosim` command.
EXIT_OK = 0
EXIT_SIMULATION_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130


class PviCosimError(Exception):
    """Base of the errors that end a command with a one-line message instead of a traceback."""

    exit_code = EXIT_SIMULATION_FAILED


class BadInput(PviCosimError):
    """The user's input (scenario, FMU path, option) is wrong; exit code 2."""

    exit_code = EXIT_BAD_INPUT


class SimulationError(PviCosimError):
    """An FMU failed or the run could not go on; exit code 1.

    `component` and `time` say where; `log` holds what the FMU logged before the failure.
    """

    exit_code = EXIT_SIMULATION_FAILED

    def __init__(self, message: str, *, component: str | None = None, time: float | None = None,
                 log: list[str] | None = None) -> None:
        super().__init__(message)
        self.component = component
        self.time = time
        self.log = list(log or [])


class OutputError(PviCosimError):
    """Results could not be written (output folder missing or not writable, disk full); exit code 1."""

    exit_code = EXIT_SIMULATION_FAILED


class FinishedEarly(SimulationError):
    """A unit ended the simulation as the FMI standard lets it (FMI 2.0: fmi2Discard with
    fmi2Terminated; FMI 3.0: terminateSimulation). Not a failure: the run ends as "finished_early",
    exit code 0, with the rows so far and this message as its note."""

    exit_code = EXIT_OK
