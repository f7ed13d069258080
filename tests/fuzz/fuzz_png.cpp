#include "fuzz.h"
#include "smpl/render/render.h"
PHD_FUZZ({
  if (size > (1 << 16)) return 0;  // stb's own limits are not ours to fuzz
  (void)render::Image::decode(input, "<fuzz>");
})
