"""The FMU archive's checks (orchestrator/cosim/archive.py) on every side of each one: a
``..`` anywhere in a member's path, not only first; a backslash or a drive letter; names
that merely contain dots; a size limit crossed by many small members, not one large one,
and met exactly; a symbolic link among ordinary members; the platform binary's folder
reported for each way it can be missing. Archives are written here with zipfile, members
added to a real FMU's."""
import os
import re
import shutil
import stat
import zipfile

import pytest
from conftest import fmu_path
from hypothesis import HealthCheck, given, settings, strategies as st

from orchestrator.cosim import archive
from orchestrator.cosim.archive import ArchiveError

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
component = st.text(alphabet="abcXYZ019_-.", min_size=1, max_size=6).filter(lambda c: c not in (".", ".."))


def with_members(path, members, base="target"):
    """A copy of a built FMU with `members` (name -> bytes or ZipInfo, bytes) added."""
    with zipfile.ZipFile(fmu_path(base)) as zin, zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            zout.writestr(info, zin.read(info.filename))
        for name, data in members.items():
            zout.writestr(name, data)
    return path


def original_size(base="target"):
    with zipfile.ZipFile(fmu_path(base)) as z:
        return sum(i.file_size for i in z.infolist())


@SETTINGS
@given(before=st.lists(component, max_size=3), after=st.lists(component, min_size=1, max_size=3),
       sep=st.sampled_from(["/", "\\"]))
def test_a_dot_dot_anywhere_in_a_member_path_is_refused(tmp_path_factory, before, after, sep):
    name = sep.join(before + [".."] + after)
    bad = with_members(tmp_path_factory.mktemp("slip") / "slip.fmu", {name: b"x"})
    with pytest.raises(ArchiveError, match="would be extracted outside the FMU's folder"):
        archive.check(bad)


@SETTINGS
@given(parts=st.lists(component, min_size=1, max_size=4))
def test_names_that_only_contain_dots_are_accepted(tmp_path_factory, parts):
    """'..x', 'a..b' and 'x.' are ordinary names: only a whole '..' part climbs."""
    name = "resources/" + "/".join(f"..{p}" if i % 2 else f"{p}..{p}" for i, p in enumerate(parts))
    ok = with_members(tmp_path_factory.mktemp("dots") / "dots.fmu", {name: b"x"})
    assert archive.check(ok) == original_size() + 1


@pytest.mark.parametrize("name", ["/abs/x", "\\abs\\x", "C:x", "c:/x/y", "resources/../../x", "a/b/c/../../../../x",
                                  "resources\\..\\..\\x"])
def test_absolute_drive_and_climbing_members_are_refused(tmp_path, name):
    bad = with_members(tmp_path / "bad.fmu", {name: b"x"})
    with pytest.raises(ArchiveError, match=re.escape(f"member {name!r} would be extracted outside")):
        archive.check(bad)


def test_a_symbolic_link_among_ordinary_members_is_refused(tmp_path):
    link = zipfile.ZipInfo("resources/link")
    link.external_attr = (stat.S_IFLNK | 0o777) << 16
    regular = zipfile.ZipInfo("resources/file")
    regular.external_attr = (stat.S_IFREG | 0o644) << 16
    ok = with_members(tmp_path / "ok.fmu", {regular: b"data"})
    assert archive.check(ok) == original_size() + 4
    bad = with_members(tmp_path / "bad.fmu", {regular: b"data", link: b"/etc/passwd"})
    with pytest.raises(ArchiveError, match="member 'resources/link' is a symbolic link"):
        archive.check(bad)


@SETTINGS
@given(count=st.integers(2, 40), data=st.data())
def test_the_size_limit_is_on_the_total_of_many_small_members(tmp_path_factory, monkeypatch, count, data):
    """`count` members each far under the limit, in any order: refused once their total
    (with the FMU's own members) passes the limit, accepted when it meets it exactly."""
    sizes = data.draw(st.lists(st.integers(1, 300), min_size=count, max_size=count))
    folder = tmp_path_factory.mktemp("many")
    many = with_members(folder / "many.fmu", {f"resources/part{i}": bytes(n) for i, n in enumerate(sizes)})
    total = original_size() + sum(sizes)
    limit = data.draw(st.integers(total - min(sizes), total - 1))      # every member fits, all of them do not
    with monkeypatch.context() as m:
        m.setattr(archive, "MAX_UNCOMPRESSED", limit)
        with pytest.raises(ArchiveError, match=rf"expands to \d+ MiB, above the limit"):
            archive.check(many)
        m.setattr(archive, "MAX_UNCOMPRESSED", total)
        assert archive.check(many) == total


def claiming(path, name, size):
    """Rewrite the uncompressed size that the central directory gives for member `name`
    (the field at offset 24 of its header, CRC and data unchanged): an archive whose headers
    claim any size, without writing it."""
    data = bytearray(path.read_bytes())
    at = 0
    while True:
        at = data.index(b"PK\x01\x02", at)
        length = int.from_bytes(data[at + 28:at + 30], "little")
        if data[at + 46:at + 46 + length] == name.encode():
            data[at + 24:at + 28] = size.to_bytes(4, "little")
            path.write_bytes(bytes(data))
            return path
        at += 46


def test_the_limit_is_512_mib_of_uncompressed_size_as_the_headers_claim_it(tmp_path):
    """No monkeypatching: headers claiming exactly 512 MiB in all pass, one byte more is
    refused, before any member is read."""
    rest = archive.MAX_UNCOMPRESSED - original_size()
    fmu = with_members(tmp_path / "claims.fmu", {"resources/big": b"x"})
    assert archive.check(claiming(fmu, "resources/big", rest)) == 512 * 2**20
    with pytest.raises(ArchiveError, match=r"expands to 512 MiB, above the limit of 512 MiB"):
        archive.check(claiming(fmu, "resources/big", rest + 1))


def test_the_size_in_the_message_is_rounded_to_the_nearest_mib(tmp_path):
    """Headers claiming 700.75 MiB in all: the message says 701 MiB, not 700."""
    fmu = with_members(tmp_path / "claims.fmu", {"resources/big": b"x"})
    claims = claiming(fmu, "resources/big", int(700.75 * 2**20) - original_size())
    with pytest.raises(ArchiveError, match=r"expands to 701 MiB, above the limit of 512 MiB"):
        archive.check(claims)


def test_a_path_that_cannot_be_read_is_one_error_naming_it(tmp_path):
    with pytest.raises(ArchiveError, match=r"gone\.fmu: cannot read"):
        archive.check(tmp_path / "gone.fmu")
    with pytest.raises(ArchiveError, match=r"folder\.fmu: cannot read"):
        (tmp_path / "folder.fmu").mkdir()
        archive.check(tmp_path / "folder.fmu")


def test_a_member_that_cannot_be_written_is_one_error_and_leaves_no_folder(tmp_path):
    """'resources/a' a file and 'resources/a/b' below it: the second cannot be extracted."""
    clash = with_members(tmp_path / "clash.fmu", {"resources/a": b"file", "resources/a/b": b"below a file"})
    extractions = archive._Extractions()
    with pytest.raises(ArchiveError, match=r"member 'resources/a/b' cannot be extracted to "):
        extractions.acquire(clash)
    assert extractions.folders() == []


def test_extractions_are_released_and_cleared_even_when_their_folder_is_gone(tmp_path):
    """A temporary folder a cleaner removed first: releasing or clearing it is no error,
    and clear() removes every folder it still holds."""
    extractions = archive._Extractions()
    first = with_members(tmp_path / "first.fmu", {"resources/x": b"1"})
    second = with_members(tmp_path / "second.fmu", {"resources/y": b"2"})
    key, folder = extractions.acquire(first)
    shutil.rmtree(folder)
    extractions.release(key)
    _, folder = extractions.acquire(first)
    _, other = extractions.acquire(second)
    shutil.rmtree(folder)
    extractions.clear()
    assert not os.path.exists(other) and extractions.folders() == []


def patch_central_entry(path, name: str, patches: dict):
    """`path` with the central directory's header of member `name` patched: offset from the
    header's start -> bytes (the zip format's central file header: +6 the version needed
    to extract, +8 the flags, +46 the name)."""
    data = bytearray(path.read_bytes())
    at = data.find(b"PK\x01\x02")
    while data[at + 46:at + 46 + int.from_bytes(data[at + 28:at + 30], "little")] != name.encode():
        at = data.find(b"PK\x01\x02", at + 4)
        assert at >= 0, f"no central header of {name}"
    for offset, value in patches.items():
        data[at + offset:at + offset + len(value)] = value
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("patches, reason", [
    ({6: (134).to_bytes(2, "little")}, r"zip file version 13\.4"),  # zipfile's NotImplementedError
    # the UTF-8 flag on a name whose bytes are not UTF-8: a UnicodeDecodeError (a ValueError)
    ({8: (0x800).to_bytes(2, "little"), 46 + len("resources/"): b"\xe9"}, r"can't decode byte 0xe9"),
])
def test_a_zip_whose_directory_zipfile_cannot_read_is_one_error(tmp_path, patches, reason):
    """Errors zipfile raises on opening an archive that are not BadZipFile (found by
    changing bytes of a real FMU's central directory at random)."""
    fmu = with_members(tmp_path / "patched.fmu", {"resources/eta": b"x"})
    patch_central_entry(fmu, "resources/eta", patches)
    with pytest.raises(ArchiveError, match=rf"patched\.fmu: not a readable zip archive: .*{reason}"):
        archive.check(fmu)


def test_an_archive_without_a_model_description_is_not_an_fmu(tmp_path):
    bare = tmp_path / "bare.fmu"
    with zipfile.ZipFile(bare, "w") as z:
        z.writestr("modelDescription.xml.bak", "<x/>")
        z.writestr("docs/modelDescription.xml", "<x/>")
    with pytest.raises(ArchiveError, match=r"not an FMU \(no modelDescription.xml\)"):
        archive.check(bare)


@pytest.mark.parametrize("identifier", ["9lives", "a-b", "a b", "", "a.b", "x\n"])
def test_a_model_identifier_that_is_no_c_identifier_is_refused(identifier):
    with pytest.raises(ArchiveError, match="is not a C identifier"):
        archive.require_binary(fmu_path("target"), identifier)


def test_an_archive_that_cannot_be_read_when_its_binary_is_looked_for_is_one_error(tmp_path):
    """require_binary runs after check, but the file may have gone or changed since."""
    with pytest.raises(ArchiveError, match=r"gone\.fmu: cannot read"):
        archive.require_binary(tmp_path / "gone.fmu", "target")
    (tmp_path / "junk.fmu").write_bytes(b"PK\x03\x04 not a zip")
    with pytest.raises(ArchiveError, match=r"junk\.fmu: cannot read"):
        archive.require_binary(tmp_path / "junk.fmu", "target")


def test_the_platform_binary_is_found_and_each_way_it_can_be_missing_is_named(tmp_path):
    assert archive.require_binary(fmu_path("target"), "target") == "binaries/linux64/target.so"
    # FMI 3.0 names the platform folder by its tuple: an FMI 2.0 archive has none of it
    assert archive.require_binary(fmu_path("target", 3), "target", fmi_version=3) == "binaries/x86_64-linux/target.so"
    # (linux64 among others: a build with the Windows cross-compiler has win64 too)
    with pytest.raises(ArchiveError, match=r"no binary for this platform \(x86_64-linux\): expected "
                                           r"binaries/x86_64-linux/target\.so; it has binaries for [^;]*\blinux64\b"):
        archive.require_binary(fmu_path("target"), "target", fmi_version=3)
    with pytest.raises(ArchiveError, match=r"expected binaries/linux64/other\.so; binaries/linux64/ holds target\.so; "
                                           r"it carries its sources"):
        archive.require_binary(fmu_path("target"), "other")
    elsewhere = tmp_path / "elsewhere.fmu"
    with zipfile.ZipFile(elsewhere, "w") as z:
        z.writestr("modelDescription.xml", "<x/>")
        z.writestr("binaries/win64/target.dll", b"")
        z.writestr("binaries/darwin64/target.dylib", b"")
        z.writestr("binaries/readme.txt", b"")
    with pytest.raises(ArchiveError, match=r"it has binaries for darwin64, win64 only$"):
        archive.require_binary(elsewhere, "target")
