"""The overload report (relloc_sim.overload): what counts as lost or too late."""

from __future__ import annotations

from types import SimpleNamespace

from relloc_sim.overload import summarize, warning_text


def _status(name: str, **values: str) -> SimpleNamespace:
    return SimpleNamespace(
        name=name, values=[SimpleNamespace(key=k, value=v) for k, v in values.items()]
    )


def test_fixes_placed_out_of_sequence_are_not_an_overload() -> None:
    """fuser_node counts a late fix it applied at its own stamp as
    rejected_measurement_late: used, not lost, so no warning (the default demo printed
    one for a single such fix); a stale fix or a lost message is one."""
    placed = _status("relloc_fuser: robot2", rejected_measurement_late="3")
    rep = summarize([placed])
    assert not rep.overloaded and warning_text(rep) == ""
    stale = _status("relloc_fuser: robot2", rejected_measurement_stale="2")
    assert summarize([stale]).late == {"relloc_fuser: robot2 rejected_measurement_stale": 2}
    lost = _status(
        "/robot1/fuser_node: inputs", **{"/robot1/odom/received": "10", "/robot1/odom/lost": "4"}
    )
    rep = summarize([lost])
    assert rep.overloaded and rep.lost == 4 and "4 inputs lost" in warning_text(rep)


def test_relay_increments_dropped_as_too_late_are_an_overload() -> None:
    """The relay filter drops increments stamped more than relay_max_delay before its
    newest one (relay_increment_too_late: lost information, reported); those it replayed
    in their place (relay_increment_late) are used, not an overload."""
    replayed = _status("relloc_fuser: robot1", relay_increment_late="5")
    assert not summarize([replayed]).overloaded
    dropped = _status("relloc_fuser: robot1", relay_increment_too_late="7")
    rep = summarize([dropped])
    assert rep.overloaded and rep.late == {"relloc_fuser: robot1 relay_increment_too_late": 7}
