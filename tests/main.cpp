// The Catch2 main (Debian's catch2 2.x, single header).
#define CATCH_CONFIG_MAIN
#include <catch2/catch.hpp>
