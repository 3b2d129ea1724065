"""Registry: entries, checksums, the offline mirror, the download cache (file:// URLs only: no
test downloads anything), and the data set embedded in the package."""

import hashlib
import pathlib
import urllib.request

import pytest
from helpers.paths import ROOT
from test_datasets_samples import real_data

from jaxmbd import datasets as ds
from jaxmbd.datasets import registry


@pytest.fixture(autouse=True)
def no_network(monkeypatch):
    real = urllib.request.urlopen

    def local_only(url, *a, **k):
        assert str(url).startswith("file:"), f"a test tried to download {url}"
        return real(url, *a, **k)

    monkeypatch.setattr(urllib.request, "urlopen", local_only)


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _dataset(tmp_path, contents: dict[str, bytes], remote: dict[str, bytes] | None = None) -> ds.DataSet:
    """A throw-away data set whose files are served from tmp_path/remote via file:// URLs."""
    src = tmp_path / "remote"
    src.mkdir(exist_ok=True)
    files = []
    for name, data in contents.items():
        (src / name).write_bytes((remote or contents).get(name, data))
        files.append(ds.RemoteFile(name, _sha(data), (src / name).as_uri(), len(data)))
    return ds.DataSet("toy", "toy data", tuple(files), "CC0", "nobody", "file:///", True)


def test_registry_entries():
    assert set(ds.REGISTRY) >= {"opensim-subject01", "csu-gait2d-subject7"}
    for entry in ds.REGISTRY.values():
        assert entry.licence and entry.citation and entry.homepage.startswith("https://")
        for f in entry.files:
            assert len(f.sha256) == 64 and int(f.sha256, 16) >= 0
            assert f.url is None or f.url.startswith("https://")
    csu = ds.get("csu-gait2d-subject7")
    assert csu.licence == "Apache-2.0" and csu.redistributable
    assert not ds.get("opensim-subject01").redistributable
    assert "opensim-org/opensim-models" in ds.get("opensim-subject01").file("subject01_walk_grf.mot").url
    with pytest.raises(KeyError, match="known are"):
        ds.get("nope")


def test_fetch_from_mirror_verifies_and_never_downloads(tmp_path, monkeypatch):
    toy = _dataset(tmp_path, {"a.txt": b"alpha", "b.txt": b"beta"})
    mirror = tmp_path / "mirror"
    (mirror / "toy").mkdir(parents=True)
    (mirror / "toy" / "a.txt").write_bytes(b"alpha")
    monkeypatch.setenv("JAXMBD_DATA_MIRROR", str(mirror))
    assert ds.fetch(toy, files="a.txt") == mirror / "toy"
    with pytest.raises(FileNotFoundError, match="b.txt"):
        ds.fetch(toy)  # in the mirror or nowhere: no download
    (mirror / "toy" / "b.txt").write_bytes(b"BETA")
    with pytest.raises(ds.ChecksumError, match=r"b\.txt"):
        ds.fetch(toy)


def test_fetch_downloads_into_cache_once_and_checks(tmp_path, monkeypatch):
    monkeypatch.delenv("JAXMBD_DATA_MIRROR", raising=False)
    toy = _dataset(tmp_path, {"a.txt": b"alpha"})
    cache = tmp_path / "cache"
    folder = ds.fetch(toy, cache_dir=cache)
    assert folder == cache / "toy" and (folder / "a.txt").read_bytes() == b"alpha"
    monkeypatch.setattr(registry, "_download", lambda *a: pytest.fail("downloaded again"))
    ds.fetch(toy, cache_dir=cache)  # verified copy in the cache: no second download
    monkeypatch.undo()
    monkeypatch.delenv("JAXMBD_DATA_MIRROR", raising=False)
    (folder / "a.txt").write_bytes(b"corrupted")
    ds.fetch(toy, cache_dir=cache)  # a damaged cache copy is fetched anew
    assert (folder / "a.txt").read_bytes() == b"alpha"


def test_fetch_rejects_a_bad_download_and_deletes_it(tmp_path, monkeypatch):
    monkeypatch.delenv("JAXMBD_DATA_MIRROR", raising=False)
    toy = _dataset(tmp_path, {"a.txt": b"alpha"}, remote={"a.txt": b"tampered"})
    with pytest.raises(ds.ChecksumError) as info:
        ds.fetch(toy, cache_dir=tmp_path / "cache")
    assert "a.txt" in str(info.value) and info.value.expected == _sha(b"alpha")
    assert not (tmp_path / "cache" / "toy" / "a.txt").exists()
    assert not list((tmp_path / "cache" / "toy").glob("*.part"))


def test_fetch_without_public_url(tmp_path, monkeypatch):
    monkeypatch.delenv("JAXMBD_DATA_MIRROR", raising=False)
    toy = ds.DataSet("toy", "t", (ds.RemoteFile("x.tsv", "0" * 64, None),), "CC0", "c", "https://example.org")
    with pytest.raises(FileNotFoundError, match="no public URL"):
        ds.fetch(toy, cache_dir=tmp_path)


def test_cache_dir_and_mirror_from_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("JAXMBD_CACHE", str(tmp_path / "c"))
    assert ds.default_cache_dir() == tmp_path / "c"
    monkeypatch.delenv("JAXMBD_CACHE")
    assert ds.default_cache_dir() == pathlib.Path.home() / ".cache" / "jaxmbd"
    monkeypatch.delenv("JAXMBD_DATA_MIRROR", raising=False)
    assert ds.mirror_dir() is None and ds.mirror_dir(default=tmp_path) == tmp_path
    monkeypatch.setenv("JAXMBD_DATA_MIRROR", str(tmp_path / "m"))
    assert ds.mirror_dir(default=ROOT) == tmp_path / "m"


def test_embedded_default_data_set():
    folder = ds.embedded_path()
    entry = ds.get("csu-gait2d-subject7")
    for name in ("rawdata.txt", "LICENSE.txt"):
        assert _sha(folder.joinpath(name).read_bytes()) == entry.file(name).sha256
    readme = folder.joinpath("README.md").read_text()
    assert "GaitAnalysisToolKit 0.2.0" in readme and "Cleveland State University" in readme and "Apache" in readme
    assert "Apache License" in folder.joinpath("LICENSE-2.0.txt").read_text()
    trial = ds.load_default()
    assert isinstance(trial, ds.PlanarGaitTrial) and trial.n == 301 and trial.n_missing == 22
    with pytest.raises(KeyError):
        ds.embedded_path("opensim-subject01")  # not ours to ship


@pytest.mark.parametrize("name", ["opensim-subject01", "csu-gait2d-subject7"])
def test_real_mirror_matches_the_registry(monkeypatch, name):
    mirror = real_data(name).parent
    monkeypatch.setenv("JAXMBD_DATA_MIRROR", str(mirror))
    folder = ds.fetch(name)
    assert all((folder / f.name).is_file() for f in ds.get(name).files)
