#include "fuzz.h"
PHD_FUZZ({
  const json::Value v = json::Value::parse(input, "<fuzz>", size % 2 == 0);
  (void)json::Value::parse(v.dump(), "<dump>", true);  // what we write we can read
})
