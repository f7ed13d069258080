#include "fuzz.h"
#include "smpl/mocap.h"
PHD_FUZZ({ (void)mocap::parse_bvh(input, "<fuzz>"); })
