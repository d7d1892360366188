"""Study environments with ``traffic = "..."``: parsed, validated, and weighting the layouts."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from lmplace.errors import InputError
from lmplace.study.spec import load_spec


def _raster(tmp_path):
    img = np.full((30, 65), 255, np.uint8)
    img[:, :30] = 0  # robots drive only in the left room
    Image.fromarray(img).save(tmp_path / "traffic.png")
    (tmp_path / "traffic.yaml").write_text(
        "image: traffic.png\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    return tmp_path / "traffic.yaml"


def test_traffic_keys_parse_and_stay_out_of_old_specs(tiny_spec, tmp_path):
    raster = _raster(tmp_path)
    plain = load_spec(tiny_spec)
    assert "traffic" not in plain.to_dict()["environments"][0]  # earlier folders still resume
    text = tiny_spec.read_text().replace('name = "rooms"',
                                         'name = "rooms"\ntraffic = "traffic.yaml"')
    tiny_spec.write_text(text)
    env = load_spec(tiny_spec).environments[0]
    assert env.traffic == str(raster.resolve()) and env.allow_clutter is False


@pytest.mark.parametrize("line, key", [
    ('traffic = "nope.log"', "environments[0].traffic: expected an existing CARMEN log"),
    ('traffic = "log"', "environments[0].traffic: expected a file"),
    ('traffic_transform = "1,2"', "environments[0].traffic_transform: expected x,y,yaw_deg"),
])
def test_bad_traffic_keys_name_the_key(tiny_spec, line, key):
    tiny_spec.write_text(tiny_spec.read_text().replace('name = "rooms"',
                                                       f'name = "rooms"\n{line}'))
    with pytest.raises(InputError, match=key.replace("[", r"\[").replace("]", r"\]")):
        load_spec(tiny_spec)


def test_traffic_weights_the_study_layouts(tiny_spec, tmp_path):
    from lmplace.study.runner import compute_layouts

    _raster(tmp_path)
    text = tiny_spec.read_text()
    text = text.replace('name = "rooms"', 'name = "rooms"\n\n[[environments]]\nmap = '
                        f'"{load_spec(tiny_spec).environments[0].map}"\nname = "busy"\n'
                        'traffic = "traffic.yaml"')
    tiny_spec.write_text(text.replace('placers = ["none", "greedy", "random"]',
                                      'placers = ["greedy"]'))
    spec = load_spec(tiny_spec)
    layouts = {lay.environment: lay for lay in compute_layouts(spec, tmp_path / "out")}
    assert layouts["rooms"].site_ids != layouts["busy"].site_ids
    # working cells are 0.5 m, 13 columns: the left room and its walls are columns 0-6
    assert all(site % 13 <= 6 for site in layouts["busy"].site_ids)
    xs = json.loads((tmp_path / "out" / "layouts" / "busy" / "greedy-2.json").read_text())
    assert xs["site_ids"] == list(layouts["busy"].site_ids)
