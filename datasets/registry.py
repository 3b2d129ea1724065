"""Named data sets: where they come from, their checksums, licence and citation; fetching them
into a cache; the offline mirror (``$JAXMBD_DATA_MIRROR``); the data set shipped in the package.

Environment: ``JAXMBD_DATA_MIRROR`` = a folder laid out ``<mirror>/<data set>/<file>``; when
set, :func:`fetch` reads only from it and never downloads. ``JAXMBD_CACHE`` = download cache
(default ``~/.cache/jaxmbd``).
"""

from __future__ import annotations

import hashlib
import importlib.resources
import os
import pathlib
import tempfile
import urllib.request
from collections.abc import Sequence
from dataclasses import dataclass
from importlib.resources.abc import Traversable
from types import MappingProxyType

from ._records import PlanarGaitTrial
from .errors import ChecksumError

_OSM = "https://raw.githubusercontent.com/opensim-org/opensim-models/master/Pipelines/Gait10dof18musc/"
_GATK = "https://raw.githubusercontent.com/csu-hmc/GaitAnalysisToolKit/"


@dataclass(frozen=True)
class RemoteFile:
    """One file of a data set: ``url`` None means mirror-only (derived, no public copy)."""

    name: str
    sha256: str
    url: str | None = None
    size: int | None = None


@dataclass(frozen=True)
class DataSet:
    """A named data set: files with checksums, licence, citation, and whether we may ship it."""

    name: str
    title: str
    files: tuple[RemoteFile, ...]
    licence: str
    citation: str
    homepage: str
    redistributable: bool = False
    notes: str = ""

    def file(self, name: str) -> RemoteFile:
        for f in self.files:
            if f.name == name:
                return f
        raise KeyError(f"data set {self.name!r} has no file {name!r}; files are {[f.name for f in self.files]}")


REGISTRY = MappingProxyType(
    {
        "opensim-subject01": DataSet(
            name="opensim-subject01",
            title="OpenSim example 'subject01 walk1': markers, GRF, planar 10-dof IK and ID (gait10dof18musc)",
            files=(
                RemoteFile("subject01_walk.trc", "b7ff1d0fee39a6b035f898b38c55d4f58ac3c941be5f83c3b4849e9bc5f9aad4", _OSM + "ExperimentalData/subject01_walk.trc", 209181),
                RemoteFile("subject01_static.trc", "8e55e20f0f468df98429c895a094135316adba3e9b475a75096a91da18c5bdf7", _OSM + "ExperimentalData/subject01_static.trc", 495520),
                RemoteFile("subject01_walk_grf.mot", "c3b5b46c64e958832f402687c328ca0f6fe132ebd8ccdf613600c5422d4a2a81", _OSM + "ExperimentalData/subject01_walk_grf.mot", 223624),
                RemoteFile("subject01_walk_grf.xml", "307816039e06346094cb0b0d0d6d176935761c02c9fef34a17cfbd57a7882d22", _OSM + "ExperimentalData/subject01_walk_grf.xml", 2764),
                RemoteFile("subject01_walk_IK.mot", "10a3877abacf8c35049532d018b2bdfac7623234c8f1ce9f7a68f007f2c7c976", _OSM + "OutputReference/IK/subject01_walk_IK.mot", 28518),
                RemoteFile("subject01_walk_ID.sto", "4cf120373352a471b6c67de69c7c631ede488ab71a0bc595008e441add9019df", _OSM + "OutputReference/ID/subject01_walk_ID.sto", 28532),
                RemoteFile("subject01.osim", "e85ef0d31577f2d027b579a64f3455eb8b9887a024835ef6b9108bf023ecc468", _OSM + "OutputReference/subject01.osim", 235647),
                RemoteFile("walk_Setup_ID.xml", "2bf63ad86146fd2b569b704a452f0848d4d88b39b85c2fabf79b74869aaf5d31", _OSM + "ID/walk_Setup_ID.xml", 1771),
                RemoteFile("walk_Setup_IK.xml", "cc9169507091dd7bfa8851bad90d16e0e00f60196b145262d10167df3d0efd5c", None, 12868),
                RemoteFile("subject01_body_inertials.csv", "6a9452f2a609fb0feb8a51d5291f15ae929f90a296fa56e57a06035e78d89c4a", None, 1399),
            ),
            licence="OpenSim example data (opensim-org/opensim-models; model files CC BY 3.0, data files carry no licence text): not redistributed",
            citation="Delp SL, et al. OpenSim: open-source software to create and analyze dynamic simulations of movement. IEEE Trans Biomed Eng 54(11):1940-1950, 2007. Example data: opensim-org/opensim-models, Pipelines/Gait10dof18musc.",
            homepage="https://github.com/opensim-org/opensim-models/tree/master/Pipelines/Gait10dof18musc",
            notes="Checksums are of the project's mirror copy; the URLs point at the repository's master branch, "
            "whose files may since have changed (a mismatch is reported, never accepted). Paths seen in the "
            "repository: ExperimentalData/subject01_walk_grf.{mot,xml}, OutputReference/subject01.osim, "
            "ID/walk_Setup_ID.xml; OutputReference/IK/subject01_walk_IK.mot is the layout of OpenSim's "
            "installed example; the two .trc paths and OutputReference/ID/subject01_walk_ID.sto are unverified "
            "guesses. walk_Setup_IK.xml and subject01_body_inertials.csv are mirror-only.",
        ),
        "csu-gait2d-subject7": DataSet(
            name="csu-gait2d-subject7",
            title="Cleveland State University planar treadmill gait, right leg, 67.2 kg: 6 markers and Fx, Fy, Mz at 100 Hz",
            files=(
                RemoteFile("rawdata.txt", "07a3294ff4e15d5f2a57680857ac6ec39300b58fbbb99aba1eec8d2af08c0f58", _GATK + "acc5464292ec7587d709c2c0a3997595d7b3dfbc/gaitanalysis/octave/2d_inverse_dynamics/test/rawdata.txt", 38587),
                RemoteFile("LICENSE.txt", "7c082530eef493b29bee5aae0aef8e3dba68d1989af779047c4fce00807e577f", _GATK + "34f8e6dc07fc07157a0fbf1b10e847c9a06ad0ca/LICENSE.txt", 573),
                RemoteFile("refresults_leg2d.tsv", "5e3fba78828bf929f7d9c78f15ff54e2eccf0279995c11c571c6a589299def84", None, 52660),
            ),
            licence="Apache-2.0",
            citation="Moore JK, et al. GaitAnalysisToolKit 0.2.0, Cleveland State University Human Motion and Control Lab. doi:10.5281/zenodo.13006",
            homepage="https://github.com/csu-hmc/GaitAnalysisToolKit",
            redistributable=True,
            notes="rawdata.txt also ships in the PyPI sdist GaitAnalysisToolKit==0.2.0 "
            "(gaitanalysis/octave/2d_inverse_dynamics/test/rawdata.txt) and inside this package "
            "(embedded_path()). refresults_leg2d.tsv (lab's leg2d output) is mirror-only.",
        ),
    }
)

DEFAULT_EMBEDDED = "csu-gait2d-subject7"


def get(name: str) -> DataSet:
    """The registry entry ``name`` (KeyError listing the known names)."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown data set {name!r}; known are {sorted(REGISTRY)}") from None


def sha256(path: str | os.PathLike[str]) -> str:
    """Hex sha256 of a file."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def verify(path: str | os.PathLike[str], expected: str, url: str | None = None) -> pathlib.Path:
    """``path`` if its sha256 is ``expected``; otherwise :class:`ChecksumError` naming it."""
    actual = sha256(path)
    if actual != expected.lower():
        raise ChecksumError(path, expected, actual, url)
    return pathlib.Path(path)


def mirror_dir(default: str | os.PathLike[str] | None = None) -> pathlib.Path | None:
    """The offline mirror: ``$JAXMBD_DATA_MIRROR`` if set, else ``default`` if it is a folder."""
    env = os.environ.get("JAXMBD_DATA_MIRROR")
    if env:
        return pathlib.Path(env).expanduser()
    if default is not None and pathlib.Path(default).is_dir():
        return pathlib.Path(default)
    return None


def default_cache_dir() -> pathlib.Path:
    """Download cache: ``$JAXMBD_CACHE`` or ``~/.cache/jaxmbd``."""
    env = os.environ.get("JAXMBD_CACHE")
    return pathlib.Path(env).expanduser() if env else pathlib.Path.home() / ".cache" / "jaxmbd"


def _download(url: str, dest: pathlib.Path, timeout: float) -> None:
    dest.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=dest.name + ".", suffix=".part", dir=dest.parent)
    try:
        with os.fdopen(fd, "wb") as out, urllib.request.urlopen(url, timeout=timeout) as resp:
            for block in iter(lambda: resp.read(1 << 20), b""):
                out.write(block)
        os.replace(tmp, dest)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def fetch(name: str | DataSet, cache_dir: str | os.PathLike | None = None, *, files: Sequence[str] | None = None, timeout: float = 60.0) -> pathlib.Path:
    """Folder holding data set ``name``'s files, each verified against its sha256.

    With ``$JAXMBD_DATA_MIRROR`` set, the files are read from ``<mirror>/<name>/`` (nothing is
    downloaded; a missing file is FileNotFoundError). Otherwise they are downloaded once into
    ``cache_dir`` (default :func:`default_cache_dir`) ``/<name>/``. ``files`` limits the fetch to some
    file names; the data set's other files already in the folder are verified too (a bad
    one in the cache is deleted), so every registry file the folder holds is verified. A
    checksum mismatch raises :class:`ChecksumError` naming the file (a bad download is
    deleted, never kept).
    """
    ds = name if isinstance(name, DataSet) else get(name)
    wanted = ds.files if files is None else tuple(ds.file(f) for f in ([files] if isinstance(files, str) else files))
    mirror = mirror_dir()
    if mirror is not None:
        folder = mirror / ds.name
        for f in wanted:
            p = folder / f.name
            if not p.is_file():
                raise FileNotFoundError(f"{p}: not in the mirror $JAXMBD_DATA_MIRROR={mirror}")
            verify(p, f.sha256)
        _verify_others(folder, ds, wanted, delete=False)
        return folder
    folder = pathlib.Path(cache_dir).expanduser() / ds.name if cache_dir is not None else default_cache_dir() / ds.name
    for f in wanted:
        p = folder / f.name
        if p.is_file() and sha256(p) == f.sha256:
            continue
        if f.url is None:
            raise FileNotFoundError(f"{p}: {ds.name}/{f.name} has no public URL; put it there or set JAXMBD_DATA_MIRROR")
        _download(f.url, p, timeout)
        try:
            verify(p, f.sha256, f.url)
        except ChecksumError:
            p.unlink()
            raise
    _verify_others(folder, ds, wanted, delete=True)
    return folder


def _verify_others(folder: pathlib.Path, ds: DataSet, wanted, delete: bool) -> None:
    """Verify the data set's files in `folder` outside `wanted`: a mismatch is a ChecksumError
    (mirror), or the file is deleted (cache: it is downloaded again when asked for)."""
    for f in ds.files:
        p = folder / f.name
        if f in wanted or not p.is_file() or sha256(p) == f.sha256:
            continue
        if not delete:
            raise ChecksumError(p, f.sha256, sha256(p))
        p.unlink()


def embedded_path(name: str = DEFAULT_EMBEDDED) -> Traversable:
    """The folder of a data set shipped inside the package (an importlib.resources Traversable;
    a ``pathlib.Path`` for a normal install): ``rawdata.txt``, ``LICENSE.txt``, ``README.md``."""
    root = importlib.resources.files("jaxmbd.datasets").joinpath("_data").joinpath(name)
    if not root.is_dir():
        raise KeyError(f"no embedded data set {name!r}; embedded: {DEFAULT_EMBEDDED!r}")
    return root


def load_default() -> PlanarGaitTrial:
    """The embedded Cleveland State trial (csu-gait2d-subject7) read with :func:`read_csu`,
    after checking its sha256 against the registry (:class:`ChecksumError` if it differs)."""
    from .csu import read_csu

    with importlib.resources.as_file(embedded_path(DEFAULT_EMBEDDED).joinpath("rawdata.txt")) as p:
        verify(p, get(DEFAULT_EMBEDDED).file("rawdata.txt").sha256)
        return read_csu(p)
