#include "fuzz.h"
#include "smpl/npz.h"
PHD_FUZZ({ (void)npz::parse_npy(input, "<fuzz>"); })
