// part_colour, compiled into both the sim stage and librar_render.so (scene_draw.cpp), which
// draws the cubes in these colours without linking the stage.
#include <algorithm>
#include <cmath>

#include "rar/sim.hpp"

namespace rar::sim {

Rgb part_colour(int part, int parts) {
  // HSV to RGB with evenly spaced hues.
  const double h = 6.0 * part / std::max(parts, 1), s = 0.75, v = 0.95;
  const int sector = static_cast<int>(std::floor(h)) % 6;
  const double f = h - std::floor(h);
  const double p = v * (1 - s), q = v * (1 - s * f), t = v * (1 - s * (1 - f));
  double r = v, g = t, b = p;
  switch (sector) {
    case 0:
      r = v, g = t, b = p;
      break;
    case 1:
      r = q, g = v, b = p;
      break;
    case 2:
      r = p, g = v, b = t;
      break;
    case 3:
      r = p, g = q, b = v;
      break;
    case 4:
      r = t, g = p, b = v;
      break;
    default:
      r = v, g = p, b = q;
      break;
  }
  auto byte = [](double x) { return static_cast<unsigned char>(std::lround(x * 255)); };
  return {byte(r), byte(g), byte(b)};
}

}  // namespace rar::sim
