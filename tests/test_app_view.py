"""``casl view``'s server without a browser: what it refuses, and the readout of the level."""

from __future__ import annotations

import argparse

import pytest

import casl
from app.view import ModelView, register


def test_view_refuses_a_floor_model(tmp_path, paper_fit):
    paper_fit.model.save(tmp_path / "m.json")
    with pytest.raises(casl.CaslError, match="3-D model"):
        ModelView(tmp_path / "m.json", host="127.0.0.1", port=0)


def test_view_says_the_surface_of_each_level(tmp_path):
    data = casl.arm_dataset(seed=0)
    casl.fit(data).model.save(tmp_path / "m.json")
    view = ModelView(tmp_path / "m.json", host="127.0.0.1", port=0)
    try:
        assert view.gui_surface.content.startswith("Surface h = 0.000: ")
        view.draw(view.grid.high + 1.0)
        assert "no surface" in view.gui_surface.content
    finally:
        view.close()


def test_view_is_a_command_with_its_options():
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["view", "m.json", "--dataset", "d.json", "--port", "0"])
    assert (args.model, args.dataset, args.port, args.host) == ("m.json", "d.json", 0, "127.0.0.1")
