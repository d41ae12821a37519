// Parts overview, the drawing (in librar_render.so): each part drawn with fixed-function
// OpenGL into an OSMesa buffer, then composed into a labelled grid with OpenCV. The cache,
// the layout and the mesh reading are the stage's (overview.cpp).
//
// Choices (docs/ASSETS.md): every part is seen from the same three-quarter view of the
// item's shared frame (Y up, front towards +Z, as the Blender exports stand), so a leg looks
// like a leg in every tile; each part is fitted to its own tile so that small parts
// (dowels, brackets) stay legible, and a size bar restores the relative sizes.
#include <GL/osmesa.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <stdexcept>

#include "assets/mat_image.hpp"
#include "assets/offscreen_context.hpp"
#include "assets/render_plugin.hpp"

namespace rar {

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kAzimuthDeg = 35.0;    // camera turned from the front (+Z) towards +X
constexpr double kElevationDeg = 25.0;  // and raised above the horizon
constexpr double kCreaseDeg = 35.0;     // edges sharper than this are outlined
constexpr int kMinOutlinePixels = 12;   // outline fragments smaller than this are specks

const cv::Scalar kBackground(255, 255, 255);
const cv::Scalar kInk(20, 20, 20);

using V3 = std::array<double, 3>;

V3 sub(const V3& a, const V3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
V3 cross(const V3& a, const V3& b) {
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
double dot(const V3& a, const V3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
V3 normalized(const V3& v) {
  const double l = std::sqrt(dot(v, v));
  return l > 0 ? V3{v[0] / l, v[1] / l, v[2] / l} : V3{0, 0, 1};
}

// World -> eye rotation of the fixed view: turn the item by -azimuth about Y, then tilt it
// by +elevation about X, so the camera on +Z looks down at its front-right corner.
V3 to_eye(const V3& p) {
  const double a = -kAzimuthDeg * kPi / 180, e = kElevationDeg * kPi / 180;
  const double x1 = std::cos(a) * p[0] + std::sin(a) * p[2];
  const double z1 = -std::sin(a) * p[0] + std::cos(a) * p[2];
  const double y2 = std::cos(e) * p[1] - std::sin(e) * z1;
  const double z2 = std::sin(e) * p[1] + std::cos(e) * z1;
  return {x1, y2, z2};
}

// A part ready to draw: eye-space triangles (3 unshared vertices each) with one flat
// normal per triangle, turned towards the camera because the meshes are not reliably wound.
struct DrawablePart {
  std::vector<float> xyz, normals;
  std::vector<std::uint8_t> normal_rgb;  // the normal encoded as a colour, for outlines
  double min_x = 0, max_x = 0, min_y = 0, max_y = 0, min_z = 0, max_z = 0;
  double extent_m = 0;  // largest side of the world-space box
};

DrawablePart prepare_part(const TriangleMesh& mesh) {
  DrawablePart d;
  const Vec3 size = mesh.bounds.size();
  d.extent_m = std::max({size[0], size[1], size[2]});
  std::vector<V3> eye;
  eye.reserve(mesh.vertices.size());
  d.min_x = d.min_y = d.min_z = 1e300;
  d.max_x = d.max_y = d.max_z = -1e300;
  for (const Vec3& v : mesh.vertices) {
    const V3 p = to_eye({v[0], v[1], v[2]});
    eye.push_back(p);
    d.min_x = std::min(d.min_x, p[0]), d.max_x = std::max(d.max_x, p[0]);
    d.min_y = std::min(d.min_y, p[1]), d.max_y = std::max(d.max_y, p[1]);
    d.min_z = std::min(d.min_z, p[2]), d.max_z = std::max(d.max_z, p[2]);
  }
  d.xyz.reserve(mesh.triangles.size() * 9);
  d.normals.reserve(mesh.triangles.size() * 9);
  d.normal_rgb.reserve(mesh.triangles.size() * 9);
  for (const auto& t : mesh.triangles) {
    V3 n = cross(sub(eye[t[1]], eye[t[0]]), sub(eye[t[2]], eye[t[0]]));
    if (dot(n, n) <= 0) continue;  // degenerate
    n = normalized(n);
    if (n[2] < 0) n = {-n[0], -n[1], -n[2]};
    for (int k = 0; k < 3; ++k) {
      for (int c = 0; c < 3; ++c) {
        d.xyz.push_back(static_cast<float>(eye[t[k]][c]));
        d.normals.push_back(static_cast<float>(n[c]));
        d.normal_rgb.push_back(static_cast<std::uint8_t>(std::lround((n[c] + 1) * 127.5)));
      }
    }
  }
  return d;
}

// Fixed-function state shared by both passes: square orthographic box around the part
// (with a margin so outlines are not clipped), depth test, no culling, no dithering.
void set_view(OffscreenContext& gl, const DrawablePart& d, double* depth_range) {
  gl.make_current();
  glViewport(0, 0, gl.width(), gl.height());
  glClearColor(1, 1, 1, 1);
  glClear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT);
  const double cx = (d.min_x + d.max_x) / 2, cy = (d.min_y + d.max_y) / 2;
  const double half = std::max({d.max_x - d.min_x, d.max_y - d.min_y, 1e-9}) / 2 * 1.08;
  const double depth = std::max(d.max_z - d.min_z, 1e-9);
  const double near_plane = -(d.max_z + depth), far_plane = -(d.min_z - depth);
  *depth_range = far_plane - near_plane;
  glMatrixMode(GL_PROJECTION);
  glLoadIdentity();
  glOrtho(cx - half, cx + half, cy - half, cy + half, near_plane, far_plane);
  glMatrixMode(GL_MODELVIEW);
  glLoadIdentity();
  glEnable(GL_DEPTH_TEST);
  glDisable(GL_CULL_FACE);
  glDisable(GL_DITHER);
  glShadeModel(GL_FLAT);
}

void draw_triangles(const DrawablePart& d, bool lit) {
  glEnableClientState(GL_VERTEX_ARRAY);
  glVertexPointer(3, GL_FLOAT, 0, d.xyz.data());
  if (lit) {
    glEnableClientState(GL_NORMAL_ARRAY);
    glNormalPointer(GL_FLOAT, 0, d.normals.data());
  } else {
    glEnableClientState(GL_COLOR_ARRAY);
    glColorPointer(3, GL_UNSIGNED_BYTE, 0, d.normal_rgb.data());
  }
  glDrawArrays(GL_TRIANGLES, 0, static_cast<GLsizei>(d.xyz.size() / 3));
  glDisableClientState(GL_VERTEX_ARRAY);
  glDisableClientState(GL_NORMAL_ARRAY);
  glDisableClientState(GL_COLOR_ARRAY);
}

// Lambert shading: a key light from the upper left front, a weaker fill from the right so
// that no face of a board goes black, and ambient; all in eye space.
cv::Mat shaded_pass(OffscreenContext& gl, const DrawablePart& d, cv::Mat* depth) {
  double range = 0;
  set_view(gl, d, &range);
  const GLfloat key_dir[] = {-0.45f, 0.75f, 0.50f, 0.0f};
  const GLfloat key[] = {0.55f, 0.55f, 0.55f, 1.0f};
  const GLfloat fill_dir[] = {0.85f, 0.05f, 0.55f, 0.0f};
  const GLfloat fill[] = {0.28f, 0.28f, 0.28f, 1.0f};
  const GLfloat ambient[] = {0.38f, 0.38f, 0.38f, 1.0f};
  const GLfloat black[] = {0, 0, 0, 1};
  glLightfv(GL_LIGHT0, GL_POSITION, key_dir);
  glLightfv(GL_LIGHT0, GL_DIFFUSE, key);
  glLightfv(GL_LIGHT0, GL_SPECULAR, black);
  glLightfv(GL_LIGHT1, GL_POSITION, fill_dir);
  glLightfv(GL_LIGHT1, GL_DIFFUSE, fill);
  glLightfv(GL_LIGHT1, GL_SPECULAR, black);
  glLightModelfv(GL_LIGHT_MODEL_AMBIENT, ambient);
  glEnable(GL_LIGHT0);
  glEnable(GL_LIGHT1);
  glEnable(GL_LIGHTING);
  glEnable(GL_COLOR_MATERIAL);
  glColorMaterial(GL_FRONT_AND_BACK, GL_AMBIENT_AND_DIFFUSE);
  glColor3f(0.82f, 0.86f, 0.92f);
  draw_triangles(d, true);
  glDisable(GL_LIGHTING);
  glFinish();
  depth->create(gl.height(), gl.width(), CV_32F);
  glPixelStorei(GL_PACK_ALIGNMENT, 1);
  glReadPixels(0, 0, gl.width(), gl.height(), GL_DEPTH_COMPONENT, GL_FLOAT, depth->data);
  cv::flip(*depth, *depth, 0);  // GL rows run bottom-up
  *depth *= range;              // window depth [0, 1] -> eye-space distance
  return gl.read_bgr();
}

// Outline mask from the pixels, so that it does not depend on how the mesh is stitched
// (the SketchUp exports have T-junctions and split seams): a pixel is an outline where
// the face normal turns by more than kCreaseDeg, the depth jumps (an edge in front of a
// farther surface), or the part meets the background.
cv::Mat outline_mask(OffscreenContext& gl, const DrawablePart& d, const cv::Mat& depth,
                     double pixel_m) {
  double range = 0;
  set_view(gl, d, &range);
  draw_triangles(d, false);
  cv::Mat normals;
  gl.read_bgr().convertTo(normals, CV_32FC3, 2.0 / 255.0, -1.0);
  const cv::Mat background = depth >= range * 0.999999;
  const float crease_cos = static_cast<float>(std::cos(kCreaseDeg * kPi / 180));
  const float depth_jump = static_cast<float>(4 * pixel_m);
  cv::Mat mask(depth.size(), CV_8U, cv::Scalar(0));
  const int rows = depth.rows, cols = depth.cols;
  for (int y = 0; y < rows; ++y) {
    const auto* n0 = normals.ptr<cv::Vec3f>(y);
    const auto* n1 = normals.ptr<cv::Vec3f>(std::min(y + 1, rows - 1));
    const float* z0 = depth.ptr<float>(y);
    const float* z1 = depth.ptr<float>(std::min(y + 1, rows - 1));
    const uchar* b0 = background.ptr<uchar>(y);
    const uchar* b1 = background.ptr<uchar>(std::min(y + 1, rows - 1));
    uchar* m = mask.ptr<uchar>(y);
    for (int x = 0; x < cols; ++x) {
      const int xr = std::min(x + 1, cols - 1);
      auto edge = [&](const cv::Vec3f& na, float za, uchar ba, const cv::Vec3f& nb, float zb,
                      uchar bb) {
        if (ba || bb) return ba != bb;
        return na.dot(nb) < crease_cos || std::abs(za - zb) > depth_jump;
      };
      if (edge(n0[x], z0[x], b0[x], n0[xr], z0[xr], b0[xr]) ||
          edge(n0[x], z0[x], b0[x], n1[x], z1[x], b1[x]))
        m[x] = 255;
    }
  }
  return mask;
}

// Draws one part fitted to the square context: shaded, outlines inked, returned as BGR.
cv::Mat draw_part(OffscreenContext& gl, const DrawablePart& d) {
  cv::Mat depth;
  cv::Mat shaded = shaded_pass(gl, d, &depth);
  const double half = std::max({d.max_x - d.min_x, d.max_y - d.min_y, 1e-9}) / 2 * 1.08;
  cv::Mat mask = outline_mask(gl, d, depth, 2 * half / gl.width());
  // Densely tessellated tubes give isolated crease pixels (sliver triangles with noisy
  // normals) that read as dirt; real outlines are long connected runs, so specks go.
  cv::Mat labels, stats, centroids;
  const int n = cv::connectedComponentsWithStats(mask, labels, stats, centroids, 8, CV_32S);
  std::vector<uchar> keep(static_cast<std::size_t>(n), 0);
  for (int i = 1; i < n; ++i) keep[i] = stats.at<int>(i, cv::CC_STAT_AREA) >= kMinOutlinePixels;
  for (int y = 0; y < mask.rows; ++y) {
    const int* l = labels.ptr<int>(y);
    uchar* m = mask.ptr<uchar>(y);
    for (int x = 0; x < mask.cols; ++x) m[x] = keep[l[x]] ? 255 : 0;
  }
  // Two pixels wide at the render size: about one after the area downscale.
  cv::Mat thick;
  cv::dilate(mask, thick, cv::getStructuringElement(cv::MORPH_RECT, {2, 2}));
  shaded.setTo(cv::Scalar(30, 30, 30), thick);
  return shaded;
}

void put_centered(cv::Mat& img, const std::string& text, int cx, int baseline_y, double scale,
                  int thickness, const cv::Scalar& color) {
  int base = 0;
  const cv::Size sz = cv::getTextSize(text, cv::FONT_HERSHEY_SIMPLEX, scale, thickness, &base);
  cv::putText(img, text, {cx - sz.width / 2, baseline_y}, cv::FONT_HERSHEY_SIMPLEX, scale, color,
              thickness, cv::LINE_AA);
}

// Largest font scale (<= max_scale) at which text fits in width px.
double fit_scale(const std::string& text, int width, double max_scale, int thickness) {
  double s = max_scale;
  while (s > 0.3) {
    int base = 0;
    if (cv::getTextSize(text, cv::FONT_HERSHEY_SIMPLEX, s, thickness, &base).width <= width) break;
    s -= 0.05;
  }
  return s;
}

void draw_placeholder(cv::Mat& canvas, const OverviewLayout::Tile& t) {
  const cv::Rect r(t.x, t.y, t.draw_size, t.draw_size);
  cv::Mat roi = canvas(r);
  roi.setTo(cv::Scalar(235, 235, 235));
  for (int k = -t.draw_size; k < t.draw_size; k += 16)
    cv::line(roi, {k, t.draw_size}, {k + t.draw_size, 0}, cv::Scalar(205, 205, 205), 2);
  cv::rectangle(roi, {0, 0}, {t.draw_size - 1, t.draw_size - 1}, cv::Scalar(150, 150, 150), 2);
  put_centered(roi, "mesh missing", t.draw_size / 2, t.draw_size / 2 + 8,
               fit_scale("mesh missing", t.draw_size - 20, 0.9, 2), 2, cv::Scalar(60, 60, 160));
}

std::string cm_text(double metres) {
  char buf[32];
  const double cm = metres * 100;
  std::snprintf(buf, sizeof buf, cm < 10 ? "%.1f cm" : "%.0f cm", cm);
  return buf;
}

void draw_label(cv::Mat& canvas, const OverviewLayout::Tile& t, int part, bool placeholder,
                double extent_m, double max_extent_m, bool size_bar) {
  const std::string label = "part_" + std::to_string(part) + (placeholder ? ": mesh missing" : "");
  const int cx = t.x + t.draw_size / 2;
  put_centered(canvas, label, cx, t.label_y + 24, fit_scale(label, t.draw_size, 0.85, 2), 2,
               placeholder ? cv::Scalar(40, 40, 170) : kInk);
  if (!size_bar || placeholder || max_extent_m <= 0) return;
  // Bar at most 60% of the tile wide, leaving room for the length text beside it.
  const int max_bar = t.draw_size * 6 / 10;
  const int bar = std::max(2, static_cast<int>(std::lround(max_bar * extent_m / max_extent_m)));
  const int y = t.label_y + 36;
  const int x0 = t.x + 4;
  cv::rectangle(canvas, {x0, y - 3}, {x0 + max_bar, y + 3}, cv::Scalar(225, 225, 225), cv::FILLED);
  cv::rectangle(canvas, {x0, y - 3}, {x0 + bar, y + 3}, cv::Scalar(90, 90, 90), cv::FILLED);
  cv::putText(canvas, cm_text(extent_m), {x0 + max_bar + 8, y + 5}, cv::FONT_HERSHEY_SIMPLEX, 0.45,
              cv::Scalar(70, 70, 70), 1, cv::LINE_AA);
}

}  // namespace

OverviewDrawing draw_parts_overview(const std::vector<const TriangleMesh*>& meshes,
                                    const OverviewLayout& layout, const OverviewOptions& options) {
  OverviewDrawing out;
  cv::Mat canvas(layout.height, layout.width, CV_8UC3, kBackground);
  const int n = static_cast<int>(meshes.size());

  // Prepare every part first: the size bars need the item's largest part.
  std::vector<std::optional<DrawablePart>> parts(n);
  double max_extent = 0;
  for (int i = 0; i < n; ++i) {
    if (!meshes[i]) continue;
    parts[i] = prepare_part(*meshes[i]);
    if (parts[i]->xyz.empty()) {
      parts[i].reset();
      out.empty_parts.push_back(i);
      continue;
    }
    max_extent = std::max(max_extent, parts[i]->extent_m);
  }

  const int ss = options.supersample;
  OffscreenContext gl(options.tile_px * ss, options.tile_px * ss);
  for (int i = 0; i < n; ++i) {
    const auto& t = layout.tiles[i];
    if (parts[i]) {
      cv::Mat big = draw_part(gl, *parts[i]);
      cv::Mat small;
      cv::resize(big, small, {t.draw_size, t.draw_size}, 0, 0, cv::INTER_AREA);
      small.copyTo(canvas(cv::Rect(t.x, t.y, t.draw_size, t.draw_size)));
      cv::rectangle(canvas, {t.x, t.y}, {t.x + t.draw_size - 1, t.y + t.draw_size - 1},
                    cv::Scalar(215, 215, 215), 1);
    } else {
      draw_placeholder(canvas, t);
    }
    draw_label(canvas, t, i, !parts[i], parts[i] ? parts[i]->extent_m : 0, max_extent,
               options.size_bar);
  }

  out.png = encode_png(image_of_mat(canvas), 1);  // fast, as OpenCV's default was
  return out;
}

}  // namespace rar
