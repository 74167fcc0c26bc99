"""Why a control loop stopped, and the one way coils are switched off on every stop path."""

from __future__ import annotations

import enum
import logging

log = logging.getLogger(__name__)


class StopReason(enum.StrEnum):
    """Every way a run ends. Anything but DONE is a safe stop after a fault."""

    DONE = "done"                        # the schedule or the duration ended
    SIGNAL = "signal"                    # SIGINT / SIGTERM
    BALL_LOST = "ball_lost"              # no detection for N frames
    OUT_OF_WORKSPACE = "out_of_workspace"
    POLICY_NAN = "policy_nan"            # the controller returned NaN/inf
    SERIAL_ERROR = "serial_error"        # link lost and not recovered in time
    FIRMWARE_FAULT = "firmware_fault"    # the board reported a latched fault
    CAMERA_ERROR = "camera_error"        # the camera stopped giving frames
    DUTY_MISMATCH = "duty_mismatch"      # the board applies duties this host did not command
    LINK_STALL = "link_stall"            # the board confirmed none of this host's commands for too long

    @property
    def is_fault(self) -> bool:
        return self not in (StopReason.DONE, StopReason.SIGNAL)


MESSAGES: dict[StopReason, str] = {
    StopReason.DONE: "run complete",
    StopReason.SIGNAL: "stopped by {signal}",
    StopReason.BALL_LOST: "ball lost: no detection for {n} consecutive frames (check lighting, camera and calibration)",
    StopReason.OUT_OF_WORKSPACE: "ball left the workspace at {pos_mm} mm",
    StopReason.POLICY_NAN: "controller returned a non-finite or malformed action {action}: refusing to send it",
    StopReason.SERIAL_ERROR: "serial link lost and not recovered: {detail}",
    StopReason.FIRMWARE_FAULT: "board reported fault(s): {detail}",
    StopReason.CAMERA_ERROR: "camera error: {detail}",
    StopReason.DUTY_MISMATCH: "duty cross-check failed: {detail}",
    StopReason.LINK_STALL: "link stall: {detail}",
}


def exit_code(result: object) -> int:
    """The `pentabot` exit code of a finished run (pentabot.errors' table): 0 done, 3 a safe
    stop on a fault, 128 + N when signal N stopped it (130 SIGINT, 143 SIGTERM)."""
    from pentabot.errors import EXIT_OK, EXIT_SAFE_STOP, signal_exit_code

    reason = result.reason  # type: ignore[attr-defined]
    if reason is StopReason.SIGNAL:
        return signal_exit_code(getattr(result, "signal", None) or 2)
    return EXIT_SAFE_STOP if reason.is_fault else EXIT_OK


def coils_off(link: object, latch: bool = False) -> bool:
    """Switch every coil off through the link, never raising: returns True if the board acknowledged.

    latch=False (a normal end): zero duties, nothing latched, the next run may drive at once.
    latch=True (a fault): an emergency stop, latched on the board until someone clears it on
    purpose (`pentabot board clear`), so nothing re-applies duties by accident.
    The firmware's communication watchdog switches the coils off by itself when commands
    stop; this makes it immediate instead of after the timeout.
    """
    if link is None:
        return False
    if getattr(link, "connected", True) is False:
        log.info("link is down: the firmware watchdog switches the coils off by itself")
        return False
    for method in (("emergency_stop", "stop") if latch else ("stop", "emergency_stop")):
        fn = getattr(link, method, None)
        if fn is None:
            continue
        try:
            fn()
            return True
        except Exception as exc:  # the link may be the thing that failed
            log.warning("coils_off via %s failed: %s (the firmware watchdog will switch them off)", method, exc)
    return False
