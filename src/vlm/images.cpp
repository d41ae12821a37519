// Image re-encoding with OpenCV: the only file of the vlm stage that includes it.
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

#include "rar/util.hpp"
#include "rar/vlm.hpp"

namespace rar {

std::pair<std::string, std::string> encode_image(const std::filesystem::path& path,
                                                 const ImageOptions& options) {
  std::string raw = read_file(path);
  cv::Mat buf(1, static_cast<int>(raw.size()), CV_8UC1, raw.data());
  cv::Mat img = cv::imdecode(buf, cv::IMREAD_UNCHANGED);
  if (img.empty()) throw std::runtime_error("cannot decode image " + path.string());
  if (img.depth() != CV_8U) img.convertTo(img, CV_8U, img.depth() == CV_16U ? 1.0 / 257 : 1.0);
  if (img.channels() == 4) {
    // Transparent backgrounds (rendered parts) become white, as a viewer would show them.
    cv::Mat bgr(img.size(), CV_8UC3);
    for (int y = 0; y < img.rows; ++y)
      for (int x = 0; x < img.cols; ++x) {
        const auto& p = img.at<cv::Vec4b>(y, x);
        int a = p[3];
        for (int c = 0; c < 3; ++c)
          bgr.at<cv::Vec3b>(y, x)[c] = static_cast<uchar>((p[c] * a + 255 * (255 - a)) / 255);
      }
    img = bgr;
  } else if (img.channels() == 1) {
    cv::cvtColor(img, img, cv::COLOR_GRAY2BGR);
  }
  int longer = std::max(img.cols, img.rows);
  if (options.max_side > 0 && longer > options.max_side) {
    double scale = static_cast<double>(options.max_side) / longer;
    cv::Size size(std::max(1, static_cast<int>(img.cols * scale + 0.5)),
                  std::max(1, static_cast<int>(img.rows * scale + 0.5)));
    cv::resize(img, img, size, 0, 0, cv::INTER_AREA);
  }
  std::vector<uchar> out;
  bool ok = false;
  std::string mime;
  if (options.format == "png") {
    ok = cv::imencode(".png", img, out, {cv::IMWRITE_PNG_COMPRESSION, 6});
    mime = "image/png";
  } else if (options.format == "jpeg" || options.format == "jpg") {
    ok = cv::imencode(".jpg", img, out, {cv::IMWRITE_JPEG_QUALITY, options.quality});
    mime = "image/jpeg";
  } else {
    throw std::invalid_argument("image format must be jpeg or png, not '" + options.format + "'");
  }
  if (!ok) throw std::runtime_error("cannot encode image " + path.string());
  return {mime, std::string(out.begin(), out.end())};
}

}  // namespace rar
