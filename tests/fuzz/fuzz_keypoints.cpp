#include "fuzz.h"
#include "phd/data/keypoints_io.h"
PHD_FUZZ({ (void)phd::parse_keypoints(input, "<fuzz>"); })
