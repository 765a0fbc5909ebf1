"""Configuration: TOML, precedence flag > environment > file > defaults, and errors."""

import pytest

from engine.settings import Settings, load_settings
from engine.errors import ConfigError

GOOD = """
[index]
backend = "kdtree"
[index.options]
leafsize = 8
[quantizer]
target_distortion = 6.5
insertion = "farthest"
seed = 3
[search]
distance = "modified_hausdorff"
k = 7
radius = 20.0
"""


def test_defaults_are_the_papers():
    s = Settings()
    assert (s.backend, s.distance, s.k, s.radius) == ("fastscan", "hausdorff", 10, 15.0)
    assert (s.quantizer.method, s.quantizer.target_distortion, s.quantizer.improvement_threshold) == ("enhanced-lbg", 4.0, 0.2)


def test_file_then_environment_then_flags(tmp_path):
    path = tmp_path / "biped.toml"
    path.write_text(GOOD)
    s = load_settings(path, env={})
    assert s.backend == "kdtree" and s.backend_options == {"leafsize": 8}
    assert s.quantizer.target_distortion == 6.5 and s.quantizer.insertion == "farthest" and s.quantizer.seed == 3
    assert (s.distance, s.k, s.radius) == ("modified_hausdorff", 7, 20.0)
    assert load_settings(path, env={"BIPED_BACKEND": "faiss"}).backend == "faiss"
    assert load_settings(path, env={"BIPED_BACKEND": "faiss"}, backend="rtree").backend == "rtree"
    assert load_settings(None, env={"BIPED_CONFIG": str(path)}).k == 7
    assert load_settings(path, env={}, backend=None).backend == "kdtree"  # None means "flag not given"


@pytest.mark.parametrize("text, message", [
    ("[serach]\nk = 3\n", r"unknown section\(s\) \['serach'\]; valid: cascade, features, index, quantizer, search"),
    ("[search]\nkay = 3\n", r"unknown key\(s\) \['kay'\] in \[search\]; valid: distance, k, radius"),
    ("[quantizer]\nmethod = 'kmeans'\n", "unknown method 'kmeans'; valid: enhanced-lbg, lbg, lbg-split"),
    ("[search]\ndistance = 'energy'\n", "unknown distance 'energy'"),
    ("[search]\nk = 0\n", "k must be a positive integer"),
    ("[search]\nradius = -1\n", "radius must be a number >= 0"),
    ("[features]\nkind = 'quaternions'\n", "unknown feature kind 'quaternions'"),
    ("[search\n", "is not valid TOML"),
])
def test_bad_config_files_name_the_problem(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_settings(path, env={})


def test_missing_config_file(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_settings(tmp_path / "absent.toml", env={})


def test_the_distance_names_are_the_registries():
    from engine.codebook.distances import DISTANCES
    from engine.settings.distances import SET_DISTANCES, TRANSPORT_DISTANCES

    # the set distances are the codebook registry's; the transport ones are the two the
    # cascade dispatches to the transport search (EMD and the centroid distance)
    assert tuple(DISTANCES) == SET_DISTANCES
    assert set(TRANSPORT_DISTANCES) == {"emd", "centroid"} and not set(TRANSPORT_DISTANCES) & set(DISTANCES)
