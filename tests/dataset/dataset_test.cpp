#include "rar/dataset.hpp"
#include <gtest/gtest.h>
TEST(Dataset, Builds) { SUCCEED(); }
