#include "fuzz.h"
#include "smpl/mocap/readers.h"
PHD_FUZZ({ (void)mocap::parse_asf(input, "<fuzz>"); })
