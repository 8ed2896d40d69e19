"""``--set`` that changes nothing says so: a base field that every tracked class overrides (``--preset ab3dmot
--classes Car --set max_age=8``: Car's own max_age 2 hides it), or an override of a class that is not tracked."""

from __future__ import annotations

import argparse
import logging

from reidmot.commands.tracking import config_from_args


def _args(preset, sets, classes="Pedestrian"):
    return argparse.Namespace(preset=preset, config=None, set=sets, classes=classes)


def _messages(caplog, *a, **kw):
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="reidmot"):
        cfg = config_from_args(_args(*a, **kw))
    return cfg, [r.getMessage() for r in caplog.records]


def test_a_base_field_every_tracked_class_overrides_is_reported(caplog):
    # ab3dmot's Pedestrian settings are its base fields: --set max_age=8 reaches pedestrians, nothing to say
    cfg, msgs = _messages(caplog, "ab3dmot", ["max_age=8"])
    assert cfg.max_age == 8 and cfg.for_class("Pedestrian").max_age == 8 and msgs == []
    cfg, msgs = _messages(caplog, "ab3dmot", ["max_age=8"], classes="Car")  # Car sets its own max_age
    assert cfg.for_class("Car").max_age == 2
    assert msgs == ["max_age=8 has no effect: 'ab3dmot' sets it per class (Car.max_age=2); "
                    "use --set Car.max_age=... to change it"]
    _, msgs = _messages(caplog, "ab3dmot", ["Car.max_age=8"], classes="Car")
    assert msgs == []
    _, msgs = _messages(caplog, "default", ["max_age=8"])  # default's per_class does not touch max_age
    assert msgs == []
    _, msgs = _messages(caplog, "ab3dmot", ["min_hits=2"], classes="Car,Cyclist")
    assert len(msgs) == 1 and "Car.min_hits=3, Cyclist.min_hits=3" in msgs[0]
    # a tracked class without its own min_hits (Van) uses the base field: the change has an effect
    _, msgs = _messages(caplog, "ab3dmot", ["min_hits=2"], classes="Car,Van")
    assert msgs == []


def test_an_override_for_a_class_that_is_not_tracked_is_reported(caplog):
    _, msgs = _messages(caplog, "default", ["Car.max_age=3"])
    assert msgs == ["--set Car.…: class Car is not tracked (--classes Pedestrian); no effect"]
    _, msgs = _messages(caplog, "default", ["Car.max_age=3"], classes="Car,Pedestrian")
    assert msgs == []
