#include "fuzz.h"
#include "nn/io/npz.h"
PHD_FUZZ({
  const npz::NpzFile f = npz::NpzFile::from_bytes(input, "<fuzz>");
  for (const std::string& k : f.keys()) (void)f.at(k);
})
