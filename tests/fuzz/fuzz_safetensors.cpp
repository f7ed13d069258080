#include "fuzz.h"
#include "nn/safetensors.h"
PHD_FUZZ({ (void)nn::SafeTensors::from_bytes(input, "<fuzz>"); })
