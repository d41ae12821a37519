// The simulator's frames, drawn in librar_render.so: fixed-function OpenGL in an OSMesa
// context, number textures and screen-space labels drawn with OpenCV, key-frame thumbnails
// and the contact sheet. The stage's side (render.cpp) turns a World into a SceneView.
#include <GL/gl.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

#include "assets/mat_image.hpp"
#include "assets/offscreen_context.hpp"
#include "sim/scene_canvas.hpp"

namespace rar::sim {

namespace {

using Mat4 = std::array<double, 16>;  // column-major

Mat4 perspective(double fovy_deg, double aspect, double near, double far) {
  const double f = 1.0 / std::tan(fovy_deg * 3.14159265358979323846 / 360.0);
  Mat4 m{};
  m[0] = f / aspect;
  m[5] = f;
  m[10] = (far + near) / (near - far);
  m[11] = -1;
  m[14] = 2 * far * near / (near - far);
  return m;
}

Mat4 look_at(Point3 eye, Point3 at, Point3 up) {
  auto sub = [](Point3 a, Point3 b) { return Point3{a.x - b.x, a.y - b.y, a.z - b.z}; };
  auto norm = [](Point3 a) {
    const double n = std::sqrt(a.x * a.x + a.y * a.y + a.z * a.z);
    return Point3{a.x / n, a.y / n, a.z / n};
  };
  auto cross = [](Point3 a, Point3 b) {
    return Point3{a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
  };
  auto dot = [](Point3 a, Point3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; };
  const Point3 f = norm(sub(at, eye)), s = norm(cross(f, up)), u = cross(s, f);
  return {s.x, u.x, -f.x, 0, s.y,          u.y,          -f.y,        0,
          s.z, u.z, -f.z, 0, -dot(s, eye), -dot(u, eye), dot(f, eye), 1};
}

std::array<double, 4> mul(const Mat4& m, std::array<double, 4> v) {
  std::array<double, 4> r{};
  for (int i = 0; i < 4; ++i)
    for (int k = 0; k < 4; ++k) r[i] += m[k * 4 + i] * v[k];
  return r;
}

// A unit box (-1..1) scaled by half extents, six faces with normals and texture coords.
void draw_box(Point3 h, bool textured) {
  struct Face {
    float n[3];
    float v[4][3];
  };
  static const Face faces[6] = {
      {{1, 0, 0}, {{1, -1, -1}, {1, 1, -1}, {1, 1, 1}, {1, -1, 1}}},
      {{-1, 0, 0}, {{-1, 1, -1}, {-1, -1, -1}, {-1, -1, 1}, {-1, 1, 1}}},
      {{0, 1, 0}, {{1, 1, -1}, {-1, 1, -1}, {-1, 1, 1}, {1, 1, 1}}},
      {{0, -1, 0}, {{-1, -1, -1}, {1, -1, -1}, {1, -1, 1}, {-1, -1, 1}}},
      {{0, 0, 1}, {{-1, -1, 1}, {1, -1, 1}, {1, 1, 1}, {-1, 1, 1}}},
      {{0, 0, -1}, {{-1, 1, -1}, {1, 1, -1}, {1, -1, -1}, {-1, -1, -1}}},
  };
  static const float uv[4][2] = {{0, 1}, {1, 1}, {1, 0}, {0, 0}};
  glBegin(GL_QUADS);
  for (const Face& f : faces) {
    glNormal3fv(f.n);
    for (int k = 0; k < 4; ++k) {
      if (textured) glTexCoord2fv(uv[k]);
      glVertex3f(f.v[k][0] * h.x, f.v[k][1] * h.y, f.v[k][2] * h.z);
    }
  }
  glEnd();
}

void quad_z(double x0, double y0, double x1, double y1, double z) {
  glNormal3f(0, 0, 1);
  glVertex3d(x0, y0, z);
  glVertex3d(x1, y0, z);
  glVertex3d(x1, y1, z);
  glVertex3d(x0, y1, z);
}

// The face texture: the part's colour, a dark rim and its number, drawn by OpenCV.
cv::Mat number_texture(int part, int parts) {
  const Rgb c = part_colour(part, parts);
  cv::Mat img(64, 64, CV_8UC3, cv::Scalar(c.r, c.g, c.b));  // RGB order for GL
  cv::rectangle(img, {0, 0}, {63, 63}, cv::Scalar(40, 40, 40), 3);
  const std::string text = std::to_string(part);
  const double scale = text.size() > 1 ? 1.3 : 1.6;
  int base = 0;
  const cv::Size sz = cv::getTextSize(text, cv::FONT_HERSHEY_DUPLEX, scale, 3, &base);
  const cv::Point at((64 - sz.width) / 2, (64 + sz.height) / 2);
  cv::putText(img, text, at, cv::FONT_HERSHEY_DUPLEX, scale, cv::Scalar(255, 255, 255), 6,
              cv::LINE_AA);
  cv::putText(img, text, at, cv::FONT_HERSHEY_DUPLEX, scale, cv::Scalar(0, 0, 0), 3, cv::LINE_AA);
  return img;
}

std::string encode_png(const cv::Mat& img) { return rar::encode_png(image_of_mat(img), 1); }

class OsMesaSceneCanvas : public SceneCanvas {
 public:
  OsMesaSceneCanvas(int w, int h) : ctx(w, h) {}

  void draw(const SceneView& scene, const std::string& caption) override {
    ctx.make_current();
    const int w = ctx.width(), h = ctx.height();
    const WorldConfig& cfg = scene.config;
    const Point3 centre{cfg.assembly_centre.x, cfg.assembly_centre.y, 0};
    // Oblique view from the south, far enough to hold the storage ring.
    const double reach = cfg.storage_radius_max + 0.35;
    const double dist = reach / std::tan(23.0 * 3.14159265358979323846 / 180.0);
    const double elev = 62.0 * 3.14159265358979323846 / 180.0;
    const Point3 eye{centre.x, centre.y - dist * std::cos(elev), dist * std::sin(elev)};
    proj = perspective(46.0, static_cast<double>(w) / h, 0.1, 100.0);
    view = look_at(eye, {centre.x, centre.y - 0.3, 0}, {0, 0, 1});

    glViewport(0, 0, w, h);
    glClearColor(0.78f, 0.84f, 0.90f, 1);
    glClear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT);
    glEnable(GL_DEPTH_TEST);
    glMatrixMode(GL_PROJECTION);
    glLoadMatrixd(proj.data());
    glMatrixMode(GL_MODELVIEW);
    glLoadMatrixd(view.data());
    glEnable(GL_LIGHTING);
    glEnable(GL_LIGHT0);
    const GLfloat light_dir[4] = {0.3f, -0.5f, 1.0f, 0.0f};
    const GLfloat ambient[4] = {0.45f, 0.45f, 0.45f, 1}, diffuse[4] = {0.6f, 0.6f, 0.6f, 1};
    glLightfv(GL_LIGHT0, GL_POSITION, light_dir);
    glLightfv(GL_LIGHT0, GL_AMBIENT, ambient);
    glLightfv(GL_LIGHT0, GL_DIFFUSE, diffuse);
    glEnable(GL_COLOR_MATERIAL);
    glColorMaterial(GL_FRONT_AND_BACK, GL_AMBIENT_AND_DIFFUSE);
    glEnable(GL_NORMALIZE);

    // Floor, the assembly square (filled light, yellow rim), walls.
    const double half = cfg.workspace / 2, a = cfg.assembly_half_size;
    const double ax = centre.x, ay = centre.y;
    glBegin(GL_QUADS);
    glColor3f(0.62f, 0.62f, 0.60f);
    quad_z(-half, -half, half, half, 0);
    glColor3f(0.80f, 0.78f, 0.66f);
    quad_z(ax - a, ay - a, ax + a, ay + a, 0.001);
    glColor3f(0.95f, 0.80f, 0.10f);
    const double rim = 0.04;
    quad_z(ax - a, ay - a, ax + a, ay - a + rim, 0.002);
    quad_z(ax - a, ay + a - rim, ax + a, ay + a, 0.002);
    quad_z(ax - a, ay - a, ax - a + rim, ay + a, 0.002);
    quad_z(ax + a - rim, ay - a, ax + a, ay + a, 0.002);
    glEnd();
    glColor3f(0.45f, 0.42f, 0.40f);
    for (int side = 0; side < 4; ++side) {
      const bool along_x = side < 2;
      const double s = side % 2 == 0 ? 1 : -1;
      glPushMatrix();
      if (along_x)
        glTranslated(0, s * (half + 0.05), 0.25);
      else
        glTranslated(s * (half + 0.05), 0, 0.25);
      draw_box(along_x ? Point3{half + 0.1, 0.05, 0.25} : Point3{0.05, half + 0.1, 0.25}, false);
      glPopMatrix();
    }

    ensure_textures(scene.parts);
    const auto& boxes = scene.boxes;
    for (const auto& b : boxes) {
      glPushMatrix();
      glMultMatrixf(b.transform);
      if (b.kind == World::BoxView::kCube) {
        glEnable(GL_TEXTURE_2D);
        glTexEnvi(GL_TEXTURE_ENV, GL_TEXTURE_ENV_MODE, GL_MODULATE);
        glBindTexture(GL_TEXTURE_2D, textures[b.part]);
        glColor3f(1, 1, 1);
        draw_box(b.half_extents, true);
        glDisable(GL_TEXTURE_2D);
      } else {
        if (b.kind == World::BoxView::kChassis) glColor3f(0.15f, 0.35f, 0.20f);
        if (b.kind == World::BoxView::kWheel) glColor3f(0.08f, 0.08f, 0.08f);
        if (b.kind == World::BoxView::kCaster) glColor3f(0.7f, 0.7f, 0.7f);
        draw_box(b.half_extents, false);
      }
      glPopMatrix();
    }
    img = ctx.read_bgr();

    // Screen-space numbers above each cube, white on a dark box, and the caption.
    for (const auto& b : boxes) {
      if (b.kind != World::BoxView::kCube) continue;
      const std::array<double, 4> p{b.transform[12], b.transform[13], b.transform[14] + 0.12, 1};
      const auto clip = mul(proj, mul(view, p));
      if (clip[3] <= 0) continue;
      const int px = static_cast<int>((clip[0] / clip[3] * 0.5 + 0.5) * w);
      const int py = static_cast<int>((0.5 - clip[1] / clip[3] * 0.5) * h);
      const std::string text = std::to_string(b.part);
      int base = 0;
      const cv::Size sz = cv::getTextSize(text, cv::FONT_HERSHEY_SIMPLEX, 0.6, 2, &base);
      const cv::Point org(px - sz.width / 2, py - 6);
      const Rgb c = part_colour(b.part, scene.parts);
      cv::rectangle(img, {org.x - 3, org.y - sz.height - 3}, {org.x + sz.width + 3, org.y + 4},
                    cv::Scalar(c.b, c.g, c.r), cv::FILLED);
      cv::rectangle(img, {org.x - 3, org.y - sz.height - 3}, {org.x + sz.width + 3, org.y + 4},
                    cv::Scalar(20, 20, 20), 1);
      cv::putText(img, text, org, cv::FONT_HERSHEY_SIMPLEX, 0.6, cv::Scalar(0, 0, 0), 2,
                  cv::LINE_AA);
    }
    if (!caption.empty()) {
      cv::rectangle(img, {0, 0}, {w, 34}, cv::Scalar(30, 30, 30), cv::FILLED);
      cv::putText(img, caption, {10, 24}, cv::FONT_HERSHEY_SIMPLEX, 0.7, cv::Scalar(255, 255, 255),
                  2, cv::LINE_AA);
    }
  }

  std::string png() const override { return encode_png(img); }

  void keep_key_frame() override {
    cv::Mat thumb;
    cv::resize(img, thumb, {img.cols / 2, img.rows / 2}, 0, 0, cv::INTER_AREA);
    keys.push_back(thumb);
  }

  std::string contact_sheet_png(int max_tiles) const override {
    if (keys.empty()) throw std::runtime_error("contact sheet: no key frames were recorded");
    std::vector<std::size_t> pick;
    const std::size_t n = keys.size(), k = std::min<std::size_t>(n, std::max(max_tiles, 2));
    for (std::size_t i = 0; i < k; ++i) pick.push_back(k == 1 ? 0 : i * (n - 1) / (k - 1));
    pick.erase(std::unique(pick.begin(), pick.end()), pick.end());
    const int cols = static_cast<int>(std::ceil(std::sqrt(static_cast<double>(pick.size()))));
    const int rows = static_cast<int>((pick.size() + cols - 1) / cols);
    const int tw = keys[0].cols, th = keys[0].rows;
    cv::Mat sheet(rows * th, cols * tw, CV_8UC3, cv::Scalar(255, 255, 255));
    for (std::size_t i = 0; i < pick.size(); ++i)
      keys[pick[i]].copyTo(sheet(
          cv::Rect(static_cast<int>(i % cols) * tw, static_cast<int>(i / cols) * th, tw, th)));
    return encode_png(sheet);
  }

 private:
  void ensure_textures(int parts) {
    if (texture_parts == parts) return;
    if (!textures.empty()) glDeleteTextures(static_cast<GLsizei>(textures.size()), textures.data());
    textures.assign(parts, 0);
    glGenTextures(parts, textures.data());
    for (int i = 0; i < parts; ++i) {
      const cv::Mat img = number_texture(i, parts);
      glBindTexture(GL_TEXTURE_2D, textures[i]);
      glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, GL_LINEAR);
      glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, GL_LINEAR);
      glPixelStorei(GL_UNPACK_ALIGNMENT, 1);
      glTexImage2D(GL_TEXTURE_2D, 0, GL_RGB, img.cols, img.rows, 0, GL_RGB, GL_UNSIGNED_BYTE,
                   img.data);
    }
    texture_parts = parts;
  }

  OffscreenContext ctx;
  Mat4 proj{}, view{};
  std::vector<GLuint> textures;
  int texture_parts = 0;
  cv::Mat img;                // the picture of the last draw()
  std::vector<cv::Mat> keys;  // key-frame thumbnails, in order
};

}  // namespace

std::unique_ptr<SceneCanvas> make_scene_canvas(int width, int height) {
  return std::make_unique<OsMesaSceneCanvas>(width, height);
}

}  // namespace rar::sim
