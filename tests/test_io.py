import numpy as np
import pytest

from vprscale.io import atomic_path, read_image, save_npy


def test_interrupted_writer_leaves_nothing(tmp_path):
    target = tmp_path / "out" / "features.npy"
    with pytest.raises(KeyboardInterrupt), atomic_path(target) as tmp:
        tmp.write_bytes(b"half a file")
        raise KeyboardInterrupt
    assert not target.exists()
    assert list(target.parent.iterdir()) == []  # no temporary left behind either
    save_npy(target, np.arange(3))
    np.testing.assert_array_equal(np.load(target), [0, 1, 2])


def test_unreadable_images_name_the_file(tmp_path, shared_data):
    bad = shared_data / "webcams" / "118" / "20180607_143604.jpg"  # real bad input
    with pytest.raises(ValueError, match="20180607_143604.jpg"):
        read_image(bad)
    empty = tmp_path / "empty.png"
    empty.write_bytes(b"")
    with pytest.raises(ValueError, match="empty.png"):
        read_image(empty)
    with pytest.raises(FileNotFoundError, match="missing.jpg"):
        read_image(tmp_path / "missing.jpg")


def test_atomic_outputs_get_the_umask_mode_not_0600(tmp_path):
    """Issue 13 (smaller): every atomically written output was 0600 whatever the umask."""
    import os

    from vprscale.io import save_text

    old = os.umask(0o022)
    try:
        save_text(tmp_path / "a.txt", "x")
        os.umask(0o077)
        save_text(tmp_path / "b.txt", "x")
    finally:
        os.umask(old)
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o644
    assert (tmp_path / "b.txt").stat().st_mode & 0o777 == 0o600
