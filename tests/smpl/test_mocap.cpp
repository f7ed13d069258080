// BVH and ASF/AMC readers: hand-computed forward kinematics, channel orders, errors
// with file and line, resampling, malformed input, and the CMU clips that exist in both
// formats.
#include <catch2/catch.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "nn/io/io.h"
#include "nn/rng.h"
#include "smpl/mocap/readers.h"
#include "smpl/rotation.h"
#include "tests/test_util.h"

using mocap::Clip;
using mocap::Mat3;
using mocap::Vec3;

namespace {

const std::string kDir = "build/test_mocap";

// Writes text to build/test_mocap/NAME and returns the path.
std::string write_temp(const std::string& name, const std::string& text) {
  nn::make_dirs(kDir);
  const std::string path = kDir + "/" + name;
  nn::write_file_atomic(path, text);
  return path;
}

bool near(const Vec3& a, const Vec3& b, double tol = 1e-9) { return (a - b).norm() <= tol; }

// Two legs of a toy skeleton; lengths in centimetres.
//   frame 0: all zero (the rest pose)
//   frame 1: root at offset + (10, 20, 30), root Rz(90); knee Rx(90)
//   frame 2: zXy = 90 90 0 on zxy, xyz = 90 0 90 on xyz (the same angle per axis)
const char* kToy =
    "HIERARCHY\n"
    "ROOT hips\n"
    "{\n"
    "  OFFSET 1 2 3\n"
    "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
    "  JOINT knee\n"
    "  {\n"
    "    OFFSET 0 -10 0\n"
    "    CHANNELS 3 Zrotation Xrotation Yrotation\n"
    "    End Site\n"
    "    {\n"
    "      OFFSET 0 -20 0\n"
    "    }\n"
    "  }\n"
    "  JOINT zxy\n"
    "  {\n"
    "    OFFSET 5 0 0\n"
    "    CHANNELS 3 Zrotation Xrotation Yrotation\n"
    "    End Site\n"
    "    {\n"
    "      OFFSET 10 0 0\n"
    "    }\n"
    "  }\n"
    "  JOINT xyz\n"
    "  {\n"
    "    OFFSET -5 0 0\n"
    "    CHANNELS 3 Xrotation Yrotation Zrotation\n"
    "    End Site\n"
    "    {\n"
    "      OFFSET 10 0 0\n"
    "    }\n"
    "  }\n"
    "}\n"
    "MOTION\n"
    "Frames: 3\n"
    "Frame Time: 0.0333333\n"
    "0 0 0 0 0 0  0 0 0  0 0 0  0 0 0\n"
    "10 20 30 90 0 0  0 90 0  0 0 0  0 0 0\n"
    "0 0 0 0 0 0  0 0 0  90 90 0  90 0 90\n";

std::string replace_all(std::string s, const std::string& from, const std::string& to) {
  for (size_t at = s.find(from); at != std::string::npos; at = s.find(from, at + to.size())) s.replace(at, from.size(), to);
  return s;
}

}  // namespace

TEST_CASE("BVH: forward kinematics of a hand-written file", "[mocap]") {
  const std::string path = write_temp("toy.bvh", kToy);
  const Clip c = mocap::read_bvh(path);
  REQUIRE(c.joint_count() == 7);
  CHECK(c.frames == 3);
  CHECK(c.fps == 30.0);  // 1 / 0.0333333 snapped
  CHECK(c.source == path);
  const char* names[7] = {"hips", "knee", "knee_end", "zxy", "zxy_end", "xyz", "xyz_end"};
  const int parents[7] = {-1, 0, 1, 0, 3, 0, 5};
  for (int j = 0; j < 7; ++j) {
    CHECK(c.joints[size_t(j)].name == names[j]);
    CHECK(c.joints[size_t(j)].parent == parents[j]);
    CHECK(c.find(names[j]) == j);
  }
  CHECK(c.find("nope") == -1);
  CHECK(near(c.joints[2].offset, Vec3(0, -0.2, 0)));
  CHECK(c.translations.empty());

  // The rest pose and the all-zero frame 0: cumulative offsets, in metres.
  const std::vector<Vec3> rest = c.rest_positions();
  const Vec3 expect_rest[7] = {{0.01, 0.02, 0.03}, {0.01, -0.08, 0.03}, {0.01, -0.28, 0.03}, {0.06, 0.02, 0.03},
                               {0.16, 0.02, 0.03}, {-0.04, 0.02, 0.03}, {0.06, 0.02, 0.03}};
  const std::vector<Vec3> p0 = c.positions(0);
  for (int j = 0; j < 7; ++j) {
    CHECK(near(rest[size_t(j)], expect_rest[j], 1e-12));
    CHECK(near(p0[size_t(j)], expect_rest[j], 1e-12));
    CHECK(c.rotation(0, j).isIdentity(1e-15));
  }

  // Frame 1 by hand (cm): root (11, 22, 33), Rz(90) takes x -> y, y -> -x.
  //   knee     = root + Rz90 (0, -10, 0)                = (21, 22, 33)
  //   knee_end = knee + Rz90 Rx90 (0, -20, 0) = Rz90 (0, 0, -20) -> (21, 22, 13)
  //   zxy      = root + Rz90 (5, 0, 0)                  = (11, 27, 33); zxy_end +Rz90 (10,0,0) = (11, 37, 33)
  //   xyz      = root + Rz90 (-5, 0, 0)                 = (11, 17, 33); xyz_end = (11, 27, 33)
  std::vector<Mat3> G;
  std::vector<Vec3> p;
  c.pose(1, &G, &p);
  const Vec3 expect1[7] = {{11, 22, 33}, {21, 22, 33}, {21, 22, 13}, {11, 27, 33}, {11, 37, 33}, {11, 17, 33}, {11, 27, 33}};
  for (int j = 0; j < 7; ++j) CHECK(near(p[size_t(j)], expect1[j] * 0.01, 1e-12));
  Mat3 Rz90;
  Rz90 << 0, -1, 0, 1, 0, 0, 0, 0, 1;
  CHECK(G[0].isApprox(Rz90, 1e-12));
  CHECK(G[2].isApprox(G[1], 0));  // an End Site has no motion of its own

  // Frame 2: the same angles per axis (x = 90, z = 90), two orders.
  //   ZXY: Rz90 Rx90 (10, 0, 0) = Rz90 (10, 0, 0) = (0, 10, 0)
  //   XYZ: Rx90 Rz90 (10, 0, 0) = Rx90 (0, 10, 0) = (0, 0, 10)
  const std::vector<Vec3> p2 = c.positions(2);
  CHECK(near(p2[4] - p2[3], Vec3(0, 0.1, 0), 1e-12));
  CHECK(near(p2[6] - p2[5], Vec3(0, 0, 0.1), 1e-12));
  // And the same as smpl::euler_to_matrix with the listed order.
  const double zxy[3] = {M_PI / 2, M_PI / 2, 0}, xyz[3] = {M_PI / 2, 0, M_PI / 2};
  CHECK(c.rotation(2, 3).isApprox(smpl::euler_to_matrix(zxy, "ZXY"), 1e-12));
  CHECK(c.rotation(2, 5).isApprox(smpl::euler_to_matrix(xyz, "XYZ"), 1e-12));

  // Scale: the same file read as metres.
  const Clip m = mocap::read_bvh(path, 1.0);
  CHECK(near(m.positions(1)[2], Vec3(21, 22, 13), 1e-10));
  CHECK_THROWS_AS(c.positions(3), std::out_of_range);
  CHECK_THROWS_AS(c.positions(-1), std::out_of_range);
}

TEST_CASE("BVH: CRLF, comments, spacing and odd channel layouts", "[mocap]") {
  const Clip a = mocap::parse_bvh(kToy, "toy.bvh");
  std::string crlf = replace_all(kToy, "\n", "\r\n");
  crlf = replace_all(crlf, "  JOINT knee", "  # a comment line\r\n  JOINT   knee   // trailing comment");
  crlf = replace_all(crlf, "MOTION", "\t\r\nMOTION");
  const Clip b = mocap::parse_bvh("\xEF\xBB\xBF" + crlf, "crlf.bvh");  // with a UTF-8 byte-order mark, as Windows tools save
  REQUIRE(b.frames == a.frames);
  REQUIRE(b.joint_count() == a.joint_count());
  for (int f = 0; f < a.frames; ++f) {
    const std::vector<Vec3> pa = a.positions(f), pb = b.positions(f);
    for (int j = 0; j < a.joint_count(); ++j) CHECK(near(pa[size_t(j)], pb[size_t(j)], 0));
  }
  // No trailing newline, and blank lines between frames.
  std::string tail = kToy;
  tail = replace_all(tail, "0 0 0\n10 20", "0 0 0\n\n   \n10 20");
  tail.pop_back();
  CHECK(mocap::parse_bvh(tail, "tail.bvh").frames == 3);

  // A root without positions, a non-root joint with 6 channels in a mixed order (its
  // translation applies before its rotations, which compose in the listed order X Z Y),
  // a rotation-only root, lower-case keywords, and a hierarchy without MOTION.
  const char* mixed =
      "HIERARCHY\nROOT r\n{\n OFFSET 0 0 0\n CHANNELS 1 Yrotation\n"
      " JOINT j\n {\n  OFFSET 0 10 0\n  CHANNELS 6 Xrotation Xposition Zrotation Yposition Zposition Yrotation\n"
      "  End Site\n  {\n   OFFSET 0 0 10\n  }\n }\n}\n"
      "MOTION\nFrames: 1\nFrame Time: 0.01\n"
      "90  90 1 0 2 3 0\n";
  const Clip c = mocap::parse_bvh(mixed, "mixed.bvh", 1.0);
  REQUIRE(c.joint_count() == 3);
  REQUIRE(c.translations.size() == 3);
  CHECK(near(c.translations[1], Vec3(1, 2, 3)));
  // root: Ry90 (z -> x, x -> -z). j = Ry90 ((0, 10, 0) + (1, 2, 3)) = Ry90 (1, 12, 3) = (3, 12, -1).
  // end = j + Ry90 Rx90 Rz0 Y0 (0, 0, 10) = j + Ry90 (0, -10, 0) = j + (0, -10, 0).
  const std::vector<Vec3> p = c.positions(0);
  CHECK(near(p[1], Vec3(3, 12, -1), 1e-12));
  CHECK(near(p[2], Vec3(3, 2, -1), 1e-12));
  CHECK(c.fps == 100.0);

  // Values follow the order of the CHANNELS lines, even when a parent lists its own
  // after a child's block.
  const char* late =
      "HIERARCHY\nROOT r\n{\n OFFSET 0 0 0\n JOINT j\n {\n  OFFSET 1 0 0\n  CHANNELS 1 Zrotation\n"
      "  End Site\n  {\n   OFFSET 1 0 0\n  }\n }\n CHANNELS 3 Xposition Yposition Zposition\n}\n"
      "MOTION\nFrames: 1\nFrame Time: 0.01\n90 5 6 7\n";
  const Clip l = mocap::parse_bvh(late, "late.bvh", 1.0);
  CHECK(near(l.positions(0)[0], Vec3(5, 6, 7)));
  CHECK(near(l.positions(0)[2], Vec3(6, 7, 7), 1e-12));

  const Clip h = mocap::parse_bvh("hierarchy\nroot a\n{\noffset 1 2 3\nchannels 0\nend site\n{\noffset 0 1 0\n}\n}\n", "h.bvh", 1.0);
  CHECK(h.frames == 0);
  CHECK(h.joint_count() == 2);
  CHECK(h.joints[1].name == "a_end");
  CHECK(near(h.rest_positions()[1], Vec3(1, 3, 3)));
}

TEST_CASE("BVH: any hierarchy depth", "[mocap]") {
  const int depth = 3000;
  std::string t = "HIERARCHY\nROOT j0\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n";
  for (int k = 1; k < depth; ++k) t += "JOINT j" + std::to_string(k) + "\n{\nOFFSET 0 1 0\nCHANNELS 1 Zrotation\n";
  t += "End Site\n{\nOFFSET 0 1 0\n}\n";
  for (int k = 0; k < depth; ++k) t += "}\n";
  t += "MOTION\nFrames: 1\nFrame Time: 0.1\n0 0 0";
  for (int k = 1; k < depth; ++k) t += " 0";
  t += "\n";
  const Clip c = mocap::parse_bvh(t, "deep.bvh", 1.0);
  REQUIRE(c.joint_count() == depth + 1);
  CHECK(c.joints.back().name == "j" + std::to_string(depth - 1) + "_end");
  CHECK(near(c.positions(0).back(), Vec3(0, depth, 0), 1e-9));
}

TEST_CASE("BVH: malformed files give the file, the line and the problem", "[mocap]") {
  struct Case {
    std::string from, to;  // an edit of kToy
    int line;
    const char* what;
  };
  const Case cases[] = {
      {"  JOINT zxy\n  {\n", "  JOINT zxy\n", 16, "expected '{'"},
      {"      OFFSET 0 -20 0\n    }\n", "      OFFSET 0 -20 0\n", 33, "missing '}'"},
      {"}\nMOTION", "MOTION", 33, "missing '}'"},
      {"Xrotation Yrotation Zrotation", "Xrotation Wrotation Zrotation", 27, "unknown channel 'Wrotation'"},
      {"CHANNELS 3 Zrotation Xrotation Yrotation\n    End", "CHANNELS 3 Zrotation Xrotation\n    End", 10, "unknown channel"},
      {"10 20 30 90 0 0  0 90 0  0 0 0  0 0 0", "10 20 30 90 0 0  0 90 0  0 0 0  0 0", 38, "has 14 values, expected 15"},
      {"10 20 30 90 0 0  0 90 0  0 0 0  0 0 0", "10 20 30 90 0 0  0 90 0  0 0 0  0 0 0 7", 38, "more than 15 values"},
      {"0 0 0 0 0 0  0 0 0  90 90 0  90 0 90\n", "", 39, "truncated"},
      {"Frames: 3", "Frames: 4", 40, "truncated"},
      {"Frames: 3", "Frames: 2", 39, "more data after the 2 frames"},
      {"10 20 30 90 0 0", "10 20 abc 90 0 0", 38, "not a number: 'abc'"},
      {"10 20 30 90 0 0", "10 20 30x 90 0 0", 38, "not a number: '30x'"},
      {"10 20 30 90 0 0", "10 20 nan 90 0 0", 38, "not a number: 'nan'"},
      {"10 20 30 90 0 0", "10 20 1e999 90 0 0", 38, "not a number"},
      {"OFFSET 5 0 0", "OFFSET 5 zero 0", 17, "expected an OFFSET value"},
      {"Frames: 3", "Frames: -3", 35, "bad frame count"},
      {"Frame Time: 0.0333333", "Frame Time: 0", 36, "positive"},
      {"CHANNELS 6", "CHANNELS six", 5, "bad channel count"},
      {"HIERARCHY", "HIERARCH", 1, "expected HIERARCHY"},
      {"JOINT knee", "JOINT zxy", 15, "duplicate joint name"},
      {"    OFFSET 0 -10 0\n", "", 13, "has no OFFSET"},
      {"}\nMOTION", "}\n}\nMOTION", 34, "expected MOTION"},
      {"MOTION\n", "ROOT x\n", 34, "second ROOT"},
  };
  for (const Case& k : cases) {
    std::string text = kToy;
    const size_t at = text.find(k.from);
    REQUIRE(at != std::string::npos);
    text.replace(at, k.from.size(), k.to);
    const std::string path = write_temp("bad.bvh", text);
    INFO("edit: '" << k.from << "' -> '" << k.to << "'");
    try {
      mocap::read_bvh(path);
      FAIL("no error");
    } catch (const nn::IoError& e) {
      const std::string msg = e.what();
      CHECK_THAT(msg, Catch::StartsWith(path + ":" + std::to_string(k.line) + ": "));
      CHECK_THAT(msg, Catch::Contains(k.what));
    }
  }
  CHECK_THROWS_WITH(mocap::read_bvh(kDir + "/does_not_exist.bvh"), Catch::StartsWith(kDir + "/does_not_exist.bvh: cannot open"));
}

TEST_CASE("Clip::resampled", "[mocap]") {
  // 120 fps, 41 frames of a smoothly turning, moving, tumbling joint.
  std::string t =
      "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
      "JOINT a\n{\nOFFSET 0 10 0\nCHANNELS 3 Zrotation Xrotation Yrotation\nEnd Site\n{\nOFFSET 0 10 0\n}\n}\n}\n"
      "MOTION\nFrames: 41\nFrame Time: 0.00833333\n";
  for (int f = 0; f < 41; ++f) {
    char line[200];
    std::snprintf(line, sizeof line, "%g %g %g %g %g %g %g %g %g\n", 0.5 * f, std::sin(0.1 * f), -0.25 * f, 3.0 * f, 1.5 * f, -2.0 * f,
                  10 * std::sin(0.2 * f), 4.0 * f, 0.1 * f * f);
    t += line;
  }
  const Clip c = mocap::parse_bvh(t, "turn.bvh");
  REQUIRE(c.fps == 120.0);
  const Clip d = c.resampled(30);
  CHECK(d.fps == 30.0);
  REQUIRE(d.frames == 11);
  for (int i = 0; i < d.frames; ++i) {
    CHECK(d.root_position[size_t(i)] == c.root_position[size_t(4 * i)]);  // exactly
    for (int j = 0; j < c.joint_count(); ++j) CHECK(d.rotation(i, j) == c.rotation(4 * i, j));
  }
  // Between frames: 120 -> 240 fps puts a frame half way, by lerp and slerp.
  const Clip e = c.resampled(240);
  REQUIRE(e.frames == 81);
  CHECK(e.rotation(10, 1) == c.rotation(5, 1));
  CHECK(near(e.root_position[11], 0.5 * (c.root_position[5] + c.root_position[6]), 1e-15));
  const Mat3 A = c.rotation(5, 1), B = c.rotation(6, 1), M = e.rotation(11, 1);
  CHECK(smpl::rotation_angle_between(A, M) == Approx(0.5 * smpl::rotation_angle_between(A, B)).epsilon(1e-9));
  CHECK(smpl::rotation_angle_between(M, B) == Approx(0.5 * smpl::rotation_angle_between(A, B)).epsilon(1e-9));
  // Lower rates that do not divide: the duration is kept, no frame past the end.
  const Clip f = c.resampled(50);
  CHECK(f.frames == 17);  // 40 / 120 s = 0.333 s -> 16 steps of 1/50 s
  CHECK_THROWS_AS(c.resampled(0), std::invalid_argument);
  CHECK_THROWS_AS(c.resampled(-30), std::invalid_argument);
}

namespace {

// A three-bone skeleton in CMU's units (length 0.45: one unit is 1/0.45 inch).
//   up:   from the root, direction +y, length 2, axis 0 0 90 (C = Rz90), dof rx
//   tip:  from up's end, direction +x, length 1, no axis, dof rx ry rz
//   ext:  from tip's end, direction +x, length 1, axis 0 0 90, dof l tx
//   side: from the root, direction +x, length 1, dof rz
const char* kAsf =
    "# a tiny skeleton\n"
    ":version 1.10\n"
    ":name tiny\n"
    ":units\n"
    "  mass 1.0\n"
    "  length 0.45\n"
    "  angle deg\n"
    ":documentation\n"
    "   hand-written for the test\n"
    ":root\n"
    "   order TX TY TZ RX RY RZ\n"
    "   axis XYZ\n"
    "   position 0 0 0\n"
    "   orientation 0 0 0\n"
    ":bonedata\n"
    "  begin\n"
    "     id 1\n"
    "     name up\n"
    "     direction 0 1 0\n"
    "     length 2\n"
    "     axis 0 0 90  XYZ\n"
    "    dof rx\n"
    "    limits (-180.0 180.0)\n"
    "  end\n"
    "  begin\n"
    "     id 2\n"
    "     name tip\n"
    "     direction 1 0 0\n"
    "     length 1\n"
    "     axis 0 0 0 XYZ\n"
    "    dof rx ry rz\n"
    "    limits (-180.0 180.0)\n"
    "           (-180.0 180.0)\n"
    "           (-180.0 180.0)\n"
    "  end\n"
    "  begin\n"
    "     id 3\n"
    "     name ext\n"
    "     direction 1 0 0\n"
    "     length 1\n"
    "     axis 0 0 90 XYZ\n"
    "    dof l tx\n"
    "  end\n"
    "  begin\n"
    "     id 4\n"
    "     name side\n"
    "     direction 2 0 0\n"
    "     length 1\n"
    "     axis 0 0 0 XYZ\n"
    "    dof rz\n"
    "  end\n"
    ":hierarchy\n"
    "  begin\n"
    "    root up side\n"
    "    up tip\n"
    "    tip ext\n"
    "  end\n";

// Frame 1: root at (1, 2, 3); up rx 90; ext l 1, tx 1; side rz 90.
// Frame 2: root RY 90, up rx 90, tip and ext and side missing (zero), bones reordered.
const char* kAmc =
    "#!OML:ASF tiny.asf\n"
    ":FULLY-SPECIFIED\n"
    ":DEGREES\n"
    "1\n"
    "root 1 2 3 0 0 0\n"
    "up 90\n"
    "tip 0 0 0\n"
    "ext 1 1\n"
    "side 90\n"
    "2\n"
    "up 90\n"
    "root 0 0 0 0 90 0\n"
    "side 0\n";

}  // namespace

TEST_CASE("ASF/AMC: a tiny skeleton with a bone axis, by hand", "[mocap]") {
  // CRLF, and each with a UTF-8 byte-order mark.
  const std::string asf_path = write_temp("tiny.asf", "\xEF\xBB\xBF" + replace_all(kAsf, "\n", "\r\n"));
  const std::string amc_path = write_temp("tiny.amc", "\xEF\xBB\xBF" + std::string(kAmc));
  const mocap::Asf asf = mocap::read_asf(asf_path);
  REQUIRE(asf.bones.size() == 4);
  CHECK(asf.metres_per_unit == Approx(0.0254 / 0.45));
  CHECK(asf.find("tip") == 1);
  CHECK(asf.bones[3].direction.isApprox(Vec3(1, 0, 0)));  // normalised
  CHECK(asf.bones[0].axis.isApprox(Vec3(0, 0, M_PI / 2)));
  const Clip c = mocap::read_amc(asf, amc_path, 120);
  REQUIRE(c.frames == 2);
  CHECK(c.fps == 120);
  // The root has two bones with rotation dofs starting there: each hangs from a
  // zero-offset "<bone>_start" joint.
  const char* names[7] = {"root", "up_start", "up", "tip", "ext", "side_start", "side"};
  const int parents[7] = {-1, 0, 1, 2, 3, 0, 5};
  REQUIRE(c.joint_count() == 7);
  for (int j = 0; j < 7; ++j) {
    CHECK(c.joints[size_t(j)].name == names[j]);
    CHECK(c.joints[size_t(j)].parent == parents[j]);
  }
  const double u = 0.0254 / 0.45;
  const std::vector<Vec3> rest = c.rest_positions();
  CHECK(near(rest[2], Vec3(0, 2, 0) * u, 1e-12));  // up's end
  CHECK(near(rest[3], Vec3(1, 2, 0) * u, 1e-12));  // tip's end
  CHECK(near(rest[4], Vec3(2, 2, 0) * u, 1e-12));  // ext's end
  CHECK(near(rest[6], Vec3(1, 0, 0) * u, 1e-12));  // side's end
  CHECK(near(mocap::asf_skeleton(asf).rest_positions()[4], rest[4], 0));

  // Frame 1. up: L = C Rx90 C^-1 = the 90 degree turn about C x = +y, i.e. Ry90 (x -> -z,
  // z -> x); its own direction +y is the turning axis, so its end stays at (0, 2, 0).
  // tip = up end + Ry90 (1, 0, 0) = (0, 2, -1). ext: R = R_tip = Ry90; its end moves
  // by R_parent C (tx, 0, 0) = Ry90 (0, 1, 0) = (0, 1, 0) and l along R dir = (0, 0, -1):
  // ext = tip + Ry90 (1, 0, 0) + (0, 1, 0) + (0, 0, -1) = (0, 3, -3).
  // side = root + Rz90 (1, 0, 0) = (0, 1, 0). Everything from the root at (1, 2, 3).
  const Vec3 root1 = Vec3(1, 2, 3) * u;
  const std::vector<Vec3> p1 = c.positions(0);
  CHECK(near(p1[0], root1, 1e-12));
  CHECK(near(p1[1], root1, 1e-12));
  CHECK(near(p1[2], root1 + Vec3(0, 2, 0) * u, 1e-12));
  CHECK(near(p1[3], root1 + Vec3(0, 2, -1) * u, 1e-12));
  CHECK(near(p1[4], root1 + Vec3(0, 3, -3) * u, 1e-12));
  CHECK(near(p1[6], root1 + Vec3(0, 1, 0) * u, 1e-12));
  // Without the axis the same dof would be Rx90, sending +y to +z: not what we got.
  CHECK((p1[2] - root1 - Vec3(0, 0, 2) * u).norm() > 0.1);
  // Rotations: the root point carries nothing itself (two bones leave it), up_start
  // carries up's R, and the point "up" (one bone, tip, leaves it) carries tip's.
  Mat3 Ry90;
  Ry90 << 0, 0, 1, 0, 1, 0, -1, 0, 0;
  CHECK(c.rotation(0, 0).isIdentity(1e-12));
  CHECK(c.rotation(0, 1).isApprox(Ry90, 1e-12));
  CHECK(c.rotation(0, 2).isApprox(Ry90, 1e-12));

  // Frame 2: R_root = Ry90; up: Ry90 Ry90 = Ry180, its end = root + (0, 2, 0);
  // tip (zero) = R_up: Ry180 (1, 0, 0) = (-1, 0, 0); side (zero) = Ry90 (1, 0, 0) = (0, 0, -1).
  const std::vector<Vec3> p2 = c.positions(1);
  CHECK(near(p2[0], Vec3::Zero(), 1e-12));
  CHECK(near(p2[2], Vec3(0, 2, 0) * u, 1e-12));
  CHECK(near(p2[3], Vec3(-1, 2, 0) * u, 1e-12));
  CHECK(near(p2[4], Vec3(-2, 2, 0) * u, 1e-12));
  CHECK(near(p2[6], Vec3(0, 0, -1) * u, 1e-12));
  CHECK(c.rotation(1, 0).isApprox(Ry90, 1e-12));

  // Radians in the AMC header.
  const Clip r = mocap::parse_amc(asf, replace_all(replace_all(kAmc, ":DEGREES", ":RADIANS"), "up 90", "up 1.5707963267948966"), "r.amc");
  CHECK(near(r.positions(0)[3], p1[3], 1e-12));
}

TEST_CASE("ASF/AMC: malformed files give the file, the line and the problem", "[mocap]") {
  struct Case {
    bool amc;  // edit the AMC (else the ASF)
    std::string from, to;
    int line;
    const char* what;
  };
  const Case cases[] = {
      {true, "tip 0 0 0\n", "tip 0 0 0\nfoot 1 2\n", 8, "bone 'foot' is not in the skeleton"},
      {true, "tip 0 0 0", "tip 0 0", 7, "has 2 values, its dof list has 3"},
      {true, "tip 0 0 0", "tip 0 0 0 0", 7, "has 4 values"},
      {true, "tip 0 0 0", "tip 0 x 0", 7, "not a number: 'x'"},
      {true, "tip 0 0 0", "tip 0 inf 0", 7, "not a number: 'inf'"},
      {true, "1\nroot", "root", 4, "before the first frame"},
      {true, "side 90\n2\n", "side 90\n3\n", 10, "frame number 3 follows 1"},
      {true, "side 90\n", "side 90\ntip 1 1 1\n", 10, "given twice"},
      {false, "    up tip\n", "    up tip toe\n", 55, "unknown bone 'toe'"},
      {false, "    root up side\n", "    rooty up side\n", 54, "unknown bone 'rooty'"},
      {false, "    tip ext\n", "    tip ext\n    side up\n", 57, "second parent"},
      {false, "    root up side\n", "    root up\n", 44, "'side' is not connected"},
      {false, "    dof l tx\n  end\n", "    dof l tx\n", 43, "missing 'end'"},
      {false, "dof rx ry rz", "dof rx ry rw", 31, "unknown dof 'rw'"},
      {false, "direction 0 1 0", "direction 0 one 0", 19, "expected a direction value"},
      {false, "length 2\n", "length\n", 20, "missing the bone length"},
      {false, "     name side\n", "     name up\n", 46, "duplicate bone 'up'"},
      {false, "  end\n:hierarchy", "  end\n  end\n:hierarchy", 52, "expected 'begin'"},
      {false, "    tip ext\n  end\n", "    tip ext\n", 56, "missing 'end'"},
      {false, "angle deg", "angle grad", 7, "unknown angle unit"},
      {false, "axis 0 0 90  XYZ", "axis 0 0 90  XXZ", 21, "bad axis order"},
  };
  for (const Case& k : cases) {
    std::string asf = kAsf, amc = kAmc;
    std::string& text = k.amc ? amc : asf;
    const size_t at = text.find(k.from);
    REQUIRE(at != std::string::npos);
    text.replace(at, k.from.size(), k.to);
    const std::string asf_path = write_temp("bad.asf", asf), amc_path = write_temp("bad.amc", amc);
    INFO((k.amc ? "AMC" : "ASF") << " edit: '" << k.from << "' -> '" << k.to << "'");
    try {
      mocap::read_amc(mocap::read_asf(asf_path), amc_path);
      FAIL("no error");
    } catch (const nn::IoError& e) {
      const std::string msg = e.what();
      CHECK_THAT(msg, Catch::StartsWith((k.amc ? amc_path : asf_path) + ":" + std::to_string(k.line) + ": "));
      CHECK_THAT(msg, Catch::Contains(k.what));
    }
  }
  CHECK_THROWS_WITH(mocap::read_asf(kDir + "/missing.asf"), Catch::Contains("cannot open"));
  const mocap::Asf asf = mocap::parse_asf(kAsf, "tiny.asf");
  CHECK_THROWS_WITH(mocap::read_amc(asf, kDir + "/missing.amc"), Catch::Contains("cannot open"));
  // Missing bones in a frame are zero (frame 2 above); an empty motion is no frames.
  CHECK(mocap::parse_amc(asf, ":FULLY-SPECIFIED\n:DEGREES\n", "empty.amc").frames == 0);
}

TEST_CASE("mocap readers never crash on damaged input", "[mocap]") {
  // Every truncation and many random byte edits of valid files: each either parses or
  // throws nn::IoError (the sanitizer build checks the memory accesses).
  const std::string bvh = kToy, asf_text = kAsf, amc = kAmc;
  const mocap::Asf asf = mocap::parse_asf(asf_text, "tiny.asf");
  auto attempt = [&](int which, const std::string& text) {
    try {
      if (which == 0) {
        const Clip c = mocap::parse_bvh(text, "f.bvh");
        for (int f = 0; f < c.frames; ++f) c.positions(f);
      } else if (which == 1) {
        const Clip c = mocap::asf_skeleton(mocap::parse_asf(text, "f.asf"));
        c.rest_positions();
      } else {
        const Clip c = mocap::parse_amc(asf, text, "f.amc");
        for (int f = 0; f < c.frames; ++f) c.positions(f);
      }
    } catch (const nn::IoError&) {}
  };
  const std::string* texts[3] = {&bvh, &asf_text, &amc};
  for (int w = 0; w < 3; ++w)
    for (size_t n = 0; n < texts[w]->size(); ++n) attempt(w, texts[w]->substr(0, n));
  nn::Rng rng(7);
  const char alphabet[] = "{}#:\n\r\t 0123456789.-e+xJOINTEndSiteCHANNELSrootbeginend\0";
  for (int it = 0; it < 3000; ++it) {
    const int w = it % 3;
    std::string t = *texts[w];
    const int edits = 1 + int(rng.uniform() * 4);
    for (int e = 0; e < edits; ++e) {
      const size_t at = size_t(rng.uniform() * double(t.size()));
      const double kind = rng.uniform();
      const char ch = alphabet[size_t(rng.uniform() * (sizeof alphabet - 1))];
      if (kind < 0.4 && at < t.size())
        t[at] = ch;
      else if (kind < 0.7)
        t.insert(at, 1, ch);
      else if (at < t.size())
        t.erase(at, 1 + size_t(rng.uniform() * 8));
    }
    attempt(w, t);
  }
  SUCCEED();
}

// ---------------------------------------------------------------------------
// The CMU clips in both formats. The BVH files are the "DAZ-friendly" conversion: a
// different skeleton (another rest pose, other limb proportions), retargeted. The root
// rotation is copied exactly, which fixes the frame alignment; the limbs are compared by
// the directions of corresponding bones.
//
// Landmarks (the same anatomical point in both):
//   point            BVH joint    ASF joint (= end of that bone)
//   pelvis           hip          root
//   left hip joint   lThigh       lhipjoint       right: rThigh / rhipjoint
//   left knee        lShin        lfemur          rShin / rfemur
//   left ankle       lFoot        ltibia          rFoot / rtibia
//   left toe ball    lFoot_end    lfoot           rFoot_end / rfoot
//   left shoulder    lShldr       lclavicle       rShldr / rclavicle
//   left elbow       lForeArm     lhumerus        rForeArm / rhumerus
//   left wrist       lHand        lradius         rHand / rradius
//   neck base        neck         thorax
//   skull base       head         upperneck
// Bones: thigh (hip joint -> knee), shin (knee -> ankle), foot (ankle -> toe ball), upper
// arm (shoulder -> elbow), forearm (elbow -> wrist); torso lines: hips (right hip joint
// -> left), shoulders (right -> left), spine (pelvis -> neck base), neck (pelvis -> skull
// base).
namespace {

struct Bone {
  const char* name;
  const char *bvh_from, *bvh_to, *asf_from, *asf_to;
  bool segment;  // a limb segment: asf_to hangs from a joint carrying the bone's rotation
};

const Bone kBones[] = {
    {"left thigh", "lThigh", "lShin", "lhipjoint", "lfemur", true},
    {"right thigh", "rThigh", "rShin", "rhipjoint", "rfemur", true},
    {"left shin", "lShin", "lFoot", "lfemur", "ltibia", true},
    {"right shin", "rShin", "rFoot", "rfemur", "rtibia", true},
    {"left foot", "lFoot", "lFoot_end", "ltibia", "lfoot", true},
    {"right foot", "rFoot", "rFoot_end", "rtibia", "rfoot", true},
    {"left upper arm", "lShldr", "lForeArm", "lclavicle", "lhumerus", true},
    {"right upper arm", "rShldr", "rForeArm", "rclavicle", "rhumerus", true},
    {"left forearm", "lForeArm", "lHand", "lhumerus", "lradius", true},
    {"right forearm", "rForeArm", "rHand", "rhumerus", "rradius", true},
    {"hips", "rThigh", "lThigh", "rhipjoint", "lhipjoint", false},
    {"shoulders", "rShldr", "lShldr", "rclavicle", "lclavicle", false},
    {"spine", "hip", "neck", "root", "thorax", false},
    {"neck", "hip", "head", "root", "upperneck", false},
};

double angle_deg(const Vec3& a, const Vec3& b) { return std::atan2(a.cross(b).norm(), a.dot(b)) * 180 / M_PI; }

struct Stats {
  double mean = 0, p95 = 0;
};
Stats stats(std::vector<double> v) {
  Stats s;
  if (v.empty()) return s;
  std::sort(v.begin(), v.end());
  for (double x : v) s.mean += x;
  s.mean /= double(v.size());
  s.p95 = v[size_t(std::lround(0.95 * double(v.size() - 1)))];
  return s;
}

}  // namespace

TEST_CASE("BVH and ASF/AMC of the same CMU clips agree", "[mocap]") {
  const std::string shared = testutil::shared_data();
  if (shared.empty() || !nn::file_exists(shared + "/cmu/bvh/02/02_01.bvh")) {
    WARN("SKIPPED: no CMU data under ../shared/data (set PHD_SHARED_DATA)");
    return;
  }
  const bool report = std::getenv("PHD_MOCAP_REPORT") != nullptr;
  const char* clips[] = {"02_01", "02_02", "02_03", "02_04", "03_01", "03_02"};
  for (const char* name : clips) {
    const std::string subject = std::string(name).substr(0, 2);
    const Clip b = mocap::read_bvh(shared + "/cmu/bvh/" + subject + "/" + name + ".bvh");
    const mocap::Asf asf = mocap::read_asf(shared + "/cmu/asfamc/" + subject + "/" + subject + ".asf");
    const Clip a = mocap::read_amc(asf, shared + "/cmu/asfamc/" + subject + "/" + name + ".amc");
    INFO("clip " << name);
    CHECK(b.fps == 120.0);

    // Alignment: the offset k (BVH frame = AMC frame + k) at which the root
    // orientations agree best.
    int offset = 0;
    double best = 1e9;
    for (int k = -5; k <= 5; ++k) {
      double sum = 0;
      int n = 0;
      for (int f = std::max(0, -k); f < a.frames && f + k < b.frames; ++f, ++n)
        sum += smpl::rotation_angle_between(b.rotation(f + k, 0), a.rotation(f, 0));
      if (n > a.frames / 2 && sum / n < best) {
        best = sum / n;
        offset = k;
      }
    }
    // Every clip: the BVH starts with one extra frame (a near T-pose, zero root rotation).
    CHECK(offset == 1);
    CHECK(b.frames == a.frames + 1);
    CHECK(best * 180 / M_PI < 0.001);  // copied to the 6 digits the files hold

    const int B = int(sizeof kBones / sizeof kBones[0]);
    std::vector<int> bi0(B), bi1(B), ai0(B), ai1(B);
    for (int k = 0; k < B; ++k) {
      bi0[size_t(k)] = b.find(kBones[k].bvh_from);
      bi1[size_t(k)] = b.find(kBones[k].bvh_to);
      ai0[size_t(k)] = a.find(kBones[k].asf_from);
      ai1[size_t(k)] = a.find(kBones[k].asf_to);
      REQUIRE(std::min({bi0[size_t(k)], bi1[size_t(k)], ai0[size_t(k)], ai1[size_t(k)]}) >= 0);
      if (kBones[k].segment) REQUIRE(a.joints[size_t(ai1[size_t(k)])].parent == ai0[size_t(k)]);
    }
    std::vector<std::vector<Vec3>> db(static_cast<size_t>(B)), da(static_cast<size_t>(B));  // unit bone directions per frame
    std::vector<double> raw_torso, raw_all;
    for (int f = 0; f < a.frames && f + offset < b.frames; ++f) {
      // Per frame, relative to its own root position (directions do not depend on it).
      std::vector<Vec3> pb = b.positions(f + offset), pa = a.positions(f);
      for (Vec3& v : pb) v -= b.root_position[size_t(f + offset)];
      for (Vec3& v : pa) v -= a.root_position[size_t(f)];
      for (int k = 0; k < B; ++k) {
        const Vec3 u = (pb[size_t(bi1[size_t(k)])] - pb[size_t(bi0[size_t(k)])]).normalized();
        const Vec3 v = (pa[size_t(ai1[size_t(k)])] - pa[size_t(ai0[size_t(k)])]).normalized();
        db[size_t(k)].push_back(u);
        da[size_t(k)].push_back(v);
        raw_all.push_back(angle_deg(u, v));
        if (!kBones[k].segment) raw_torso.push_back(angle_deg(u, v));
      }
    }
    // Limb segments, rest-aligned: the two skeletons' rest poses differ (the DAZ forearm
    // bends 17 degrees forward, the CMU femur rests 20 degrees out), and the retargeting
    // kept each BVH segment at a fixed direction u in the corresponding ASF segment's
    // frame. u (2 parameters per bone) is the mean of G_asf^T d_bvh over the clip; the
    // residual angle between d_bvh and G_asf u is what the rotations disagree on.
    std::vector<double> aligned;
    std::string per_bone = " raw:";
    for (int k = 0; k < B; ++k) {
      std::vector<double> e;
      for (size_t f = 0; f < db[size_t(k)].size(); ++f) e.push_back(angle_deg(db[size_t(k)][f], da[size_t(k)][f]));
      const Stats s = stats(e);
      char line[120];
      std::snprintf(line, sizeof line, " %s %.1f/%.1f", kBones[k].name, s.mean, s.p95);
      per_bone += line;
    }
    per_bone += "; aligned:";
    for (int k = 0; k < B; ++k) {
      if (!kBones[k].segment) continue;
      const int g = a.joints[size_t(ai1[size_t(k)])].parent;  // carries R of the ASF bone
      Vec3 u = Vec3::Zero();
      for (size_t f = 0; f < db[size_t(k)].size(); ++f) u += a.rotation(int(f), g).transpose() * db[size_t(k)][f];
      u.normalize();
      std::vector<double> e;
      for (size_t f = 0; f < db[size_t(k)].size(); ++f) e.push_back(angle_deg(db[size_t(k)][f], a.rotation(int(f), g) * u));
      aligned.insert(aligned.end(), e.begin(), e.end());
      char line[120];
      std::snprintf(line, sizeof line, " %s %.1f", kBones[k].name, stats(e).mean);
      per_bone += line;
    }
    const Stats s_raw = stats(raw_all), s_torso = stats(raw_torso), s_al = stats(aligned);
    if (report)
      std::printf(
          "mocap %s: BVH frames %d, AMC frames %d, offset %d (root %.5f deg); raw bones mean %.2f p95 %.2f; "
          "torso mean %.2f p95 %.2f; limbs rest-aligned mean %.2f p95 %.2f;%s\n",
          name, b.frames, a.frames, offset, best * 180 / M_PI, s_raw.mean, s_raw.p95, s_torso.mean, s_torso.p95, s_al.mean, s_al.p95,
          per_bone.c_str());
    INFO("raw mean " << s_raw.mean << " p95 " << s_raw.p95 << "; torso mean " << s_torso.mean << " p95 " << s_torso.p95
                     << "; rest-aligned limbs mean " << s_al.mean << " p95 " << s_al.p95 << ";" << per_bone);
    // Bounds, over the six clips measured (worst clip in brackets) plus a margin:
    //   torso lines, raw:          mean 2.2-3.0, p95 4.9-13.1 (02_04: the DAZ spine bends
    //                              differently from the CMU one in that clip)
    //   limbs, rest-aligned:       mean 1.1-5.1, p95 3.9-16.3 (03_01, uneven terrain: the
    //                              retarget changed the knee flexion by up to 10 degrees)
    //   all bones, raw:            mean 6.6-8.3 (forearms 20 degrees: the rest poses)
    // A wrong composition order (M = Rx Ry Rz, or C in the other order) gives 25-65
    // degrees on the arms; a frame offset of 0 or 2 gives 0.5 degrees on the root.
    CHECK(s_torso.mean < 5);
    CHECK(s_torso.p95 < 16);
    CHECK(s_al.mean < 7);
    CHECK(s_al.p95 < 20);
    CHECK(s_raw.mean < 10);
  }
}

TEST_CASE("BVH read speed (10 MB)", "[.][mocap-speed]") {
  if (testutil::shared_data().empty()) return;
  // 57 joints like the CMU files, random values with 6 significant digits.
  std::string t = nn::read_file(testutil::shared_data() + "/cmu/bvh/02/02_01.bvh");
  t = t.substr(0, t.find("MOTION"));
  int channels = 0;
  for (size_t at = t.find("CHANNELS"); at != std::string::npos; at = t.find("CHANNELS", at + 1)) channels += std::atoi(t.c_str() + at + 8);
  nn::Rng rng(1);
  std::string data;
  int frames = 0;
  char buf[32];
  while (data.size() < 10u << 20) {
    for (int k = 0; k < channels; ++k) {
      std::snprintf(buf, sizeof buf, "%s%.6g", k ? " " : "", (rng.uniform() - 0.5) * 360);
      data += buf;
    }
    data += "\n";
    ++frames;
  }
  t += "MOTION\nFrames: " + std::to_string(frames) + "\nFrame Time: 0.00833333\n" + data;
  const std::string path = write_temp("big.bvh", t);
  const auto t0 = std::chrono::steady_clock::now();
  const Clip c = mocap::read_bvh(path);
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf("read %.1f MB, %d frames of %d joints in %.3f s\n", double(t.size()) / 1e6, c.frames, c.joint_count(), s);
  CHECK(c.frames == frames);
}
