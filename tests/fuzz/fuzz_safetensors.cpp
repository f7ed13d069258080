#include "fuzz.h"
#include "nn/io/safetensors.h"
PHD_FUZZ({ (void)nn::SafeTensors::from_bytes(input, "<fuzz>"); })
