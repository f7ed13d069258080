// AMC motion against a fixed small skeleton (the ASF is the seed corpus's skeleton).
#include "fuzz.h"
#include "smpl/mocap/readers.h"
namespace {
const char* const kAsf =
    ":version 1.10\n:name fuzz\n:units\n  mass 1.0\n  length 0.45\n  angle deg\n:root\n  order TX TY TZ RX RY RZ\n"
    "  axis XYZ\n  position 0 0 0\n  orientation 0 0 0\n:bonedata\n  begin\n    id 1\n    name lfemur\n"
    "    direction 0 -1 0\n    length 7\n    axis 0 0 20 XYZ\n    dof rx ry rz\n    limits (-160 20) (-70 70) (-60 70)\n"
    "  end\n  begin\n    id 2\n    name ltibia\n    direction 0 -1 0\n    length 7.5\n    axis 0 0 20 XYZ\n    dof rx\n"
    "    limits (-10 170)\n  end\n:hierarchy\n  begin\n    root lfemur\n    lfemur ltibia\n  end\n";
}
PHD_FUZZ({
  static const mocap::Asf asf = mocap::parse_asf(kAsf, "<fuzz.asf>");
  (void)mocap::parse_amc(asf, input, "<fuzz>");
})
