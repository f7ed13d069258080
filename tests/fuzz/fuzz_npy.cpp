#include "fuzz.h"
#include "nn/io/npz.h"
PHD_FUZZ({ (void)npz::parse_npy(input, "<fuzz>"); })
