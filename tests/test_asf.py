from __future__ import annotations

import pytest
from factories import SkeletonSpec, asf_text, write

from mocapdb.errors import ParseError
from mocapdb.ingest.asf import read_asf
from mocapdb.ingest.parts import part_of


def test_every_real_skeleton_parses(data_dir):
    files = sorted(data_dir.rglob("*.asf"))
    assert len(files) == 23
    for f in files:
        sk = read_asf(f)
        assert sk.units == {"mass": 1.0, "length": 0.45, "angle": "deg"}
        assert sk.root_order == ("tx", "ty", "tz", "rx", "ry", "rz")
        assert len(sk.bones) == 30
        assert sum(len(b.dofs) for b in sk.bones) + 6 == 62


def test_real_skeleton_details(data_dir):
    sk = read_asf(data_dir / "hdm05" / "asf" / "HDM_bd.asf")  # CRLF, Latin-1 free header
    hip = sk.bone("lhipjoint")
    assert hip.dofs == () and hip.parent is None  # kept although it has no DOF
    femur = sk.bone("lfemur")
    assert femur.dofs == ("rx", "ry", "rz")
    assert femur.axis == (0.0, 0.0, 20.0) and femur.axis_order == "XYZ"
    assert femur.limits == ((-160.0, 20.0), (-70.0, 70.0), (-60.0, 70.0))
    assert femur.parent == "lhipjoint"
    assert femur.direction == (0.34202, -0.939693, 0.0)
    assert femur.length == pytest.approx(7.34031)
    assert sk.bone("lowerneck").parent == "thorax"


def test_body_parts_match_the_papers_table(data_dir):
    # data/README.md: torso 4-24, right hand 25-36, left hand 37-48, right leg 49-55,
    # left leg 56-62 (1-based over the 62 values in AMC order).
    from mocapdb.ingest.amc import read_amc

    sk = read_asf(data_dir / "cmu" / "asf" / "02.asf")
    order = read_amc(data_dir / "cmu" / "amc" / "02_01.amc", sk).bone_order
    parts = [p for _, _, p in sk.dof_layout(order)]
    expected = (
        ["translation"] * 3
        + ["torso"] * 21
        + ["rhand"] * 12
        + ["lhand"] * 12
        + ["rleg"] * 7
        + ["lleg"] * 7
    )
    assert parts == expected


@pytest.mark.parametrize(
    "bone,part",
    [
        ("RightArm", "rhand"),
        ("LeftUpLeg", "lleg"),
        ("L_Knee", "lleg"),
        ("Spine1", "torso"),
        ("Head", "torso"),
        ("rthumb", "rhand"),
        ("lhipjoint", "lleg"),
        ("lowerneck", "torso"),
    ],
)
def test_part_names_of_other_skeletons(bone, part):
    assert part_of(bone, "rx") == part


def test_sections_in_any_order_crlf_and_latin1(tmp_path):
    text = asf_text(comment="Universit\xe4t Bonn f\xfcr")
    head, rest = text.split(":bonedata", 1)
    bonedata, hierarchy = rest.split(":hierarchy", 1)
    shuffled = ":hierarchy" + hierarchy + head + ":bonedata" + bonedata
    path = write(tmp_path / "x.asf", shuffled.replace("\n", "\r\n"))
    sk = read_asf(path)
    assert [b.name for b in sk.bones][:2] == ["lhipjoint", "lfemur"]
    assert sk.bone("ltibia").parent == "lfemur"


def test_radian_skeleton_axis_in_degrees(tmp_path):
    path = write(tmp_path / "r.asf", asf_text(SkeletonSpec(angle="rad")))
    sk = read_asf(path)
    assert sk.angle_unit == "rad"
    assert sk.bone("lfemur").axis[2] == pytest.approx(20 * 57.29577951308232)


def _broken(tmp_path, old, new, count=1):
    text = asf_text()
    assert old in text
    return write(tmp_path / "bad.asf", text.replace(old, new, count))


@pytest.mark.parametrize(
    "old,new,message",
    [
        (":bonedata", ":nothing", r"no ':bonedata' section"),
        (
            "    dof rx ry rz",
            "    dof rx ry qq",
            r":\d+: dof 'qq' is not one of rx ry rz tx ty tz l",
        ),
        (
            "    lfemur ltibia",
            "    lfemur ltibia\n    ltibia lfemur",
            r"bone 'lfemur' has two parents|cycle",
        ),
        (
            "    lowerback thorax",
            "    nobone thorax",
            r":\d+: hierarchy: parent 'nobone' is not a bone",
        ),
        ("     length 3.5", "     length abc", r":\d+: bone length: expected 1 numbers"),
        ("   axis XYZ", "   axis XYQ", r":\d+: axis order must be a permutation of XYZ"),
        ("  angle deg", "  angle grad", r":\d+: units: angle must be 'deg' or 'rad'"),
        ("     name ltibia", "     name lfemur", r"bone 'lfemur' is defined twice"),
        # A keyword given twice would silently override the first (and, unbounded, would let
        # a file make the reader step through millions of lines).
        ("     length 3.5", "     length 3.5\n     length 4", r":\d+: bone: 'length' given twice"),
        ("  mass 1.0", "  mass 1.0\n  MASS 2", r":\d+: units: 'mass' given twice"),
        ("   axis XYZ", "   axis XYZ\n   axis ZYX", r":\d+: root: 'axis' given twice"),
        ("  begin\n    root", "  begin\n    root\n    root", r":\d+: hierarchy: parent 'root' is"),
        (
            "  begin\n    root",
            "  begin\n  begin\n    root",
            r":\d+: hierarchy: 'begin' given twice",
        ),
        ("    dof rx ry rz", "    dof rx ry rx", r":\d+: dof repeats a DOF: 'rx ry rx'"),
        ("order TX TY TZ", "order TX TY TX", r":\d+: root order repeats a DOF"),
        (
            "order TX TY TZ",
            "order TX TY QQ",
            r":\d+: root order 'QQ' is not one of rx ry rz tx ty tz",
        ),
        (
            "    limits (-90.0 90.0)",
            "    limits (-90.0 90.0 1)",
            r":\d+: limits: expected '\(min max\)'",
        ),
        (":bonedata", ":a\n" * 65 + ":bonedata", r":\d+: more than 64 ':sections'"),
        (":bonedata", ":units\n:bonedata", r":\d+: section ':units' appears twice"),
        (":version 1.10", "version 1.10", r":2: expected a ':section' keyword, got 'version'"),
        # A bone of some length must point somewhere (its end would sit on its start).
        (
            "     direction 0 -1 0",
            "     direction 0 0 0",
            r":\d+: bone '\w+' has length 2.5 but direction 0 0 0: expected a unit vector",
        ),
    ],
)
def test_bad_skeletons(tmp_path, old, new, message):
    with pytest.raises(ParseError, match=message):
        read_asf(_broken(tmp_path, old, new))


def test_line_numbers_are_the_files_lines(tmp_path):
    # Lines end at LF, CRLF or a lone CR only: 0x85 and 0x0c in a Latin-1 comment (which
    # str.splitlines takes for line ends) must not shift the numbers after them.
    for newline in ("\n", "\r\n", "\r"):
        text = asf_text(comment="caf\x85 \x0c page").replace("length 3.5", "length x")
        line = text[: text.index("length x")].count("\n") + 1
        path = write(tmp_path / "l.asf", text.replace("\n", newline))
        with pytest.raises(ParseError, match=rf"l\.asf:{line}: bone length"):
            read_asf(path)


def test_lone_cr_line_ends(tmp_path):
    sk = read_asf(write(tmp_path / "mac.asf", asf_text().replace("\n", "\r")))
    assert len(sk.bones) == len(SkeletonSpec().bones)


def test_bone_lookup(tmp_path):
    sk = read_asf(write(tmp_path / "s.asf", asf_text()))
    assert sk.bone("ltibia").parent == "lfemur"
    with pytest.raises(KeyError):
        sk.bone("nobone")


def test_cycle_detected(tmp_path):
    spec = SkeletonSpec(bones=(("a", "b", ("rx",)), ("b", "a", ("rx",))))
    with pytest.raises(ParseError, match="cycle through bone"):
        read_asf(write(tmp_path / "c.asf", asf_text(spec)))


def test_missing_root_and_empty_and_binary(tmp_path):
    with pytest.raises(ParseError, match="empty file"):
        read_asf(write(tmp_path / "e.asf", ""))
    with pytest.raises(ParseError, match="binary data"):
        read_asf(write(tmp_path / "b.asf", b"\x00\x01\x02garbage"))


def test_unreadable_and_directory(tmp_path):
    with pytest.raises(ParseError, match="is a directory"):
        read_asf(tmp_path)
    with pytest.raises(ParseError, match="cannot read file"):
        read_asf(tmp_path / "missing.asf")


def test_a_bone_of_length_zero_may_have_any_direction(tmp_path):
    text = asf_text().replace(
        "     direction 0 -1 0\n     length 2.5", "     direction 0 0 0\n     length 0", 1
    )
    assert "length 0\n" in text
    assert read_asf(write(tmp_path / "z.asf", text)).bones[0].length == 0
