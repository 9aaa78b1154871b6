"""catwarp.records: the JSON every benchmark and evaluation writes."""

import json

import numpy as np

from catwarp.records import dumps, write_json


def test_dumps_reads_back_as_json_dumps_and_puts_arrays_on_one_line(tmp_path):
  payload = {
    "device": "cpu", "n": 3, "nested": {"empty": {}, "none": [], "rows": [{"x": [1.5, None]}, 2]},
    "paths": [[[0.0, 0.1], [0.2, 0.3]], [[1.0, 1.1], [None, None]]], "f32": np.float32(0.25), "nan": float("nan"),
  }  # fmt: skip
  text = dumps(payload)
  assert json.dumps(json.loads(text)) == json.dumps(json.loads(json.dumps(payload, default=float)))
  lines = text.splitlines()
  assert '  "paths": [[[0.0, 0.1], [0.2, 0.3]], [[1.0, 1.1], [null, null]]],' in lines  # an array: one line
  assert '  "nested": {' in lines and '        "x": [1.5, null]' in lines  # dicts and mixed lists: indented
  assert dumps([]) == "[]" and dumps({}) == "{}" and dumps(2) == "2"
  path = write_json(tmp_path / "r.json", payload)
  assert path.read_text() == text and not list(tmp_path.glob(".*.tmp"))
