import pytest

from mira_common.data_dir import DATA_DIR_ENV, PathRefused, cell_data_dir, confined_path


def test_names_and_paths_inside_the_data_directory_are_kept(tmp_path):
    assert confined_path("fits/seed-5.scene", tmp_path, "path") == (tmp_path / "fits/seed-5.scene").resolve()
    inside = tmp_path / "captures" / "c1"
    assert confined_path(str(inside), tmp_path, "save_dir") == inside.resolve()
    assert confined_path("a/../b", tmp_path, "path") == (tmp_path / "b").resolve()


@pytest.mark.parametrize("requested", ["../escape.scene", "/etc/passwd", "a/../../x", "/", ""])
def test_paths_that_leave_it_are_refused_naming_the_field(tmp_path, requested):
    root = tmp_path / "data"
    root.mkdir()
    with pytest.raises(PathRefused, match=r"^save_dir: "):
        confined_path(requested, root, "save_dir")


def test_a_link_that_points_out_is_refused(tmp_path):
    root = tmp_path / "data"
    outside = tmp_path / "outside"
    root.mkdir()
    outside.mkdir()
    (root / "out").symlink_to(outside)
    with pytest.raises(PathRefused, match="outside the cell's data directory"):
        confined_path("out/scene.bin", root, "path")
    with pytest.raises(PathRefused, match="NUL"):
        confined_path("a\0b", root, "path")


def test_the_directory_comes_from_the_parameter_then_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv(DATA_DIR_ENV, str(tmp_path / "env"))
    assert str(cell_data_dir("/srv/cell")) == "/srv/cell"
    assert cell_data_dir() == tmp_path / "env"
    monkeypatch.delenv(DATA_DIR_ENV)
    monkeypatch.setenv("MIRA_ROOT", str(tmp_path))
    assert cell_data_dir() == tmp_path / "data"


def test_an_overlong_path_is_refused_before_the_file_system_sees_it(tmp_path):
    with pytest.raises(PathRefused, match="longer than"):
        confined_path("x" * 5000, tmp_path, "path")
