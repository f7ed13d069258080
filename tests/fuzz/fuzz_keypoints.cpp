#include "fuzz.h"
#include "phd/keypoints_io.h"
PHD_FUZZ({ (void)phd::parse_keypoints(input, "<fuzz>"); })
