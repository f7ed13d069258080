// tests/fuzz — libFuzzer targets for every reader (make fuzz). A reader may reject its
// input only with the project's error types (nn::IoError, json::Error); anything else —
// a crash, a sanitizer report, another exception, a hang — is a bug.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

#include "nn/io/io.h"
#include "nn/io/json.h"

#define PHD_FUZZ(body)                                                      \
  extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) { \
    const std::string input(reinterpret_cast<const char*>(data), size);     \
    try {                                                                   \
      body;                                                                 \
    } catch (const nn::IoError&) {                                          \
    } catch (const json::Error&) {}                                         \
    return 0;                                                               \
  }
