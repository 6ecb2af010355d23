/* The host build of the golden runner has no expected results to compare with. */
#include "golden_expected.h"

const golden_expected_t golden_expected = {0u, 0u, 0u, 0u, {0}};
