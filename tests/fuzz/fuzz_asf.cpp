#include "fuzz.h"
#include "smpl/mocap.h"
PHD_FUZZ({ (void)mocap::parse_asf(input, "<fuzz>"); })
