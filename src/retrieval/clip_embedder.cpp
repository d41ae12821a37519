// CLIP ViT-B/32 as an Embedder: tokenizer, image decoding and error messages here; the
// TorchScript module runs in librar_clip_torch.so (torch_plugin.hpp).
#include <algorithm>
#include <atomic>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "rar/dataset.hpp"
#include "rar/image.hpp"
#include "rar/log.hpp"
#include "rar/retrieval.hpp"
#include "rar/util.hpp"
#include "retrieval/internal.hpp"
#include "retrieval/torch_plugin.hpp"

namespace rar {
namespace {

constexpr int kInputSide = 224;
constexpr std::size_t kBatch = 16;

std::string checkpoint_hint() {
  return " (give the TorchScript ViT-B/32 checkpoint with --clip-model or $RAR_CLIP_MODEL; "
         "tools/fetch-clip.sh downloads it and checks its SHA-256)";
}

// Checked before the vocabulary so that a missing checkpoint is the error reported.
void check_model_file(const std::filesystem::path& model) {
  if (model.empty()) throw std::runtime_error("no CLIP checkpoint given" + checkpoint_hint());
  if (!std::filesystem::is_regular_file(model))
    throw std::runtime_error("CLIP checkpoint " + model.string() + " does not exist" +
                             checkpoint_hint());
}

std::vector<std::vector<float>> rows_of(const torch_plugin::Matrix& m, std::size_t expected) {
  if (static_cast<std::size_t>(m.rows) != expected)
    throw std::runtime_error("CLIP model returned " + std::to_string(m.rows) + " rows for " +
                             std::to_string(expected) + " inputs" + checkpoint_hint());
  std::vector<std::vector<float>> rows;
  for (std::int64_t r = 0; r < m.rows; ++r)
    rows.emplace_back(m.values.begin() + r * m.cols, m.values.begin() + (r + 1) * m.cols);
  return rows;
}

std::unique_ptr<torch_plugin::Model> load_model(const std::filesystem::path& model) {
  try {
    return std::make_unique<torch_plugin::Model>(model);
  } catch (const std::runtime_error& e) {
    throw std::runtime_error("CLIP checkpoint " + model.string() +
                             " is not a TorchScript archive torch can load: " + e.what() +
                             checkpoint_hint());
  }
}

// The checkpoint's SHA-256, read from the work dir's file-hash cache while the file is
// unchanged: hashing OpenAI's 338 MB (or a 578 MiB full-size test model) took ~2 s per run.
std::string checkpoint_sha256(const std::filesystem::path& model,
                              const std::filesystem::path& work_dir) {
  FileHashCache hashes(file_hash_cache_path(work_dir));
  std::string sha = hashes.sha256(model);
  hashes.save();
  return sha;
}

class ClipEmbedder final : public Embedder {
 public:
  ClipEmbedder(const std::filesystem::path& model, const std::filesystem::path& vocab,
               const std::filesystem::path& work_dir)
      : tokenizer_((check_model_file(model), ClipTokenizer::load(vocab))),
        module_(load_model(model)) {
    for (const char* method : {"encode_image", "encode_text"})
      if (!module_->has_method(method))
        throw std::runtime_error("CLIP checkpoint " + model.string() + " has no method " + method +
                                 checkpoint_hint());
    fingerprint_ = "clip-torchscript-" + checkpoint_sha256(model, work_dir) + "-preprocess-v1";
    if (!work_dir.empty())
      text_cache_file_ = work_dir / "retrieval" /
                         ("clip-texts-" + sha256_hex(fingerprint_).substr(0, 16) + ".json");
  }

  std::string name() const override { return "clip"; }
  std::string fingerprint() const override { return fingerprint_; }
  // Known from the first embedding; only a caller asking before any embedding pays for a
  // trial encode (a full text-encoder pass, ~1.7 s with real weights on one core).
  int dim() const override {
    if (dim_ == 0) embed_texts({"a diagram"});
    return dim_;
  }
  bool supports_text() const override { return true; }

  std::vector<std::vector<float>> embed_images(
      const std::vector<std::filesystem::path>& images) const override {
    constexpr std::size_t kPixels = 3 * kInputSide * kInputSide;
    std::vector<std::vector<float>> out;
    std::vector<float> batch;
    for (std::size_t start = 0; start < images.size(); start += kBatch) {
      const std::size_t n = std::min(kBatch, images.size() - start);
      batch.resize(n * kPixels);
      for (std::size_t i = 0; i < n; ++i) {
        const std::vector<float> pixels = clip_preprocess_file(images[start + i]);
        std::copy(pixels.begin(), pixels.end(), batch.begin() + i * kPixels);
      }
      auto rows = run("encode_image", batch.data(),
                      {static_cast<std::int64_t>(n), 3, kInputSide, kInputSide}, n);
      out.insert(out.end(), rows.begin(), rows.end());
    }
    return out;
  }

  // With a work dir, each distinct text is encoded once per checkpoint and kept in
  // <work>/retrieval/clip-texts-<key>.json: the text queries name only the category, so
  // every run asks for the same ~6 texts, and each is a full text-encoder pass (seconds
  // with full-size weights on one core, most of a run whose image index is cached).
  std::vector<std::vector<float>> embed_texts(
      const std::vector<std::string>& texts) const override {
    if (text_cache_file_.empty()) return encode_texts(texts);
    std::vector<std::string> missing;  // distinct texts not cached yet
    {
      std::lock_guard lock(text_mu_);
      load_text_cache();
      for (const std::string& t : texts)
        if (!text_cache_.count(t) && std::find(missing.begin(), missing.end(), t) == missing.end())
          missing.push_back(t);
    }
    if (!missing.empty()) {
      auto rows = encode_texts(missing);
      std::lock_guard lock(text_mu_);
      for (std::size_t i = 0; i < missing.size(); ++i) text_cache_[missing[i]] = std::move(rows[i]);
      save_text_cache();
    }
    std::lock_guard lock(text_mu_);
    std::vector<std::vector<float>> out;
    for (const std::string& t : texts) out.push_back(text_cache_.at(t));
    if (dim_ == 0 && !out.empty()) dim_ = static_cast<int>(out[0].size());
    return out;
  }

 private:
  void load_text_cache() const {
    if (text_cache_loaded_) return;
    text_cache_loaded_ = true;
    std::error_code ec;
    if (!std::filesystem::is_regular_file(text_cache_file_, ec)) return;
    try {
      const auto j = nlohmann::json::parse(read_file(text_cache_file_));
      if (j.at("version").get<int>() != 1 || j.at("embedder").get<std::string>() != fingerprint_)
        return;
      for (const auto& e : j.at("texts"))
        text_cache_[e.at("text").get<std::string>()] = e.at("vector").get<std::vector<float>>();
    } catch (const std::exception& e) {  // a damaged cache only costs the encoding
      rar::log::debug("ignoring unusable text-embedding cache {}: {}", text_cache_file_.string(),
                      e.what());
      text_cache_.clear();
    }
  }

  void save_text_cache() const {
    nlohmann::json texts = nlohmann::json::array();
    for (const auto& [text, v] : text_cache_) texts.push_back({{"text", text}, {"vector", v}});
    try {
      write_file_atomic(
          text_cache_file_,
          nlohmann::json{{"version", 1}, {"embedder", fingerprint_}, {"texts", texts}}.dump());
    } catch (const std::exception& e) {
      rar::log::warn("cannot save the text-embedding cache {}: {}", text_cache_file_.string(),
                     e.what());
    }
  }

  std::vector<std::vector<float>> encode_texts(const std::vector<std::string>& texts) const {
    constexpr std::size_t kContext = ClipTokenizer::kContextLength;
    std::vector<std::vector<float>> out;
    std::vector<std::int64_t> tokens;
    for (std::size_t start = 0; start < texts.size(); start += kBatch) {
      const std::size_t n = std::min(kBatch, texts.size() - start);
      tokens.resize(n * kContext);
      for (std::size_t i = 0; i < n; ++i) {
        const std::vector<std::int64_t> ids = tokenizer_.tokenize(texts[start + i]);
        std::copy(ids.begin(), ids.end(), tokens.begin() + i * kContext);
      }
      auto rows = run("encode_text", tokens.data(),
                      {static_cast<std::int64_t>(n), static_cast<std::int64_t>(kContext)}, n);
      out.insert(out.end(), rows.begin(), rows.end());
    }
    return out;
  }

  template <class T>
  std::vector<std::vector<float>> run(const char* method, const T* input,
                                      const std::vector<std::int64_t>& shape, std::size_t n) const {
    try {
      auto rows = rows_of(module_->run(method, input, shape), n);
      if (!rows.empty()) dim_ = static_cast<int>(rows[0].size());
      return rows;
    } catch (const std::runtime_error& e) {
      throw std::runtime_error(std::string("CLIP ") + e.what() + checkpoint_hint());
    }
  }

  ClipTokenizer tokenizer_;
  std::unique_ptr<torch_plugin::Model> module_;
  std::string fingerprint_;
  mutable std::atomic<int> dim_{0};        // 0 until the first embedding
  std::filesystem::path text_cache_file_;  // empty: no work dir, nothing kept
  mutable std::mutex text_mu_;
  mutable bool text_cache_loaded_ = false;
  mutable std::map<std::string, std::vector<float>> text_cache_;
};

}  // namespace

std::vector<float> clip_preprocess(const std::uint8_t* rgb, int width, int height) {
  if (!rgb || width <= 0 || height <= 0)
    throw std::invalid_argument("clip_preprocess: empty image");
  return torch_plugin::clip_preprocess(rgb, width, height);
}

// The same RGB pixels cv::imread(IMREAD_COLOR) gave for the 8-bit PNG and JPEG pages and
// overviews the project renders (the same libjpeg decode); where they differ, alpha is now
// composited on white rather than dropped, and 16-bit samples are rounded (v / 257) rather
// than truncated (v >> 8). Resizing and normalisation are unchanged (torch_plugin.cpp).
std::vector<float> clip_preprocess_file(const std::filesystem::path& image) {
  Image rgb;
  try {
    rgb = to_rgb8(read_image(image));
  } catch (const std::runtime_error& e) {
    throw DataError(std::string(e.what()) + " (CLIP preprocessing)");
  }
  return clip_preprocess(rgb.data.data(), rgb.width, rgb.height);
}

std::unique_ptr<Embedder> make_clip_embedder(const std::filesystem::path& model,
                                             const std::filesystem::path& vocab,
                                             const std::filesystem::path& work_dir) {
  return std::make_unique<ClipEmbedder>(model, vocab, work_dir);
}

}  // namespace rar
