// CLIP PLUMBING tests: they prove the wiring (TorchScript loading, tensor shapes and
// dtypes, batching, preprocessing, errors), not CLIP's quality. The model is a tiny
// random-weight TorchScript module written at test time by tiny_clip.py with Debian's
// python3-torch; no CLIP weights exist on these machines.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>

#include "rar/image.hpp"
#include "rar/retrieval.hpp"
#include "rar/util.hpp"
#include "retrieval_support.hpp"

namespace rar {
namespace {

namespace fs = std::filesystem;

const std::string kScript = std::string(RAR_SOURCE_DIR) + "/tests/retrieval/tiny_clip.py";

std::string python(const std::string& args) {
  const auto r = test::run_command("/usr/bin/python3 '" + kScript + "' " + args);
  EXPECT_EQ(r.exit_code, 0) << r.out;
  return r.out;
}

template <typename T>
void write_raw(const fs::path& p, const T* data, std::size_t n) {
  std::ofstream(p, std::ios::binary).write(reinterpret_cast<const char*>(data), n * sizeof(T));
}

std::vector<float> read_floats(const fs::path& p) {
  const std::string bytes = read_file(p);
  std::vector<float> v(bytes.size() / sizeof(float));
  std::memcpy(v.data(), bytes.data(), v.size() * sizeof(float));
  return v;
}

double max_abs_diff(const std::vector<float>& a, const std::vector<float>& b) {
  EXPECT_EQ(a.size(), b.size());
  double m = 0;
  for (std::size_t i = 0; i < std::min(a.size(), b.size()); ++i)
    m = std::max(m, static_cast<double>(std::fabs(a[i] - b[i])));
  return m;
}

// Raw 8-bit RGB of an image file as clip_preprocess_file decodes it (the pixels both sides
// start from).
struct RawImage {
  fs::path file;
  int width = 0, height = 0;
};
RawImage raw_rgb(const fs::path& image, const fs::path& out) {
  const Image rgb = to_rgb8(read_image(image));
  write_raw(out, rgb.data.data(), rgb.data.size());
  return {out, rgb.width, rgb.height};
}

class ClipPlumbing : public ::testing::Test {
 protected:
  void SetUp() override {
    RAR_REQUIRE_PYTHON_TORCH();
    RAR_REQUIRE_CLIP_VOCAB(v);
    vocab = v;
    // The models are made once per version of the script and shared by the test processes
    // (ctest runs each test in its own process; every python call costs seconds).
    models = fs::temp_directory_path() / ("rar-tiny-clip-" + sha256_file(kScript).substr(0, 12));
    if (!fs::exists(models / "tiny_clip.pt")) {
      fs::create_directories(models);
      python("models '" + models.string() + "'");
    }
  }
  fs::path model() const { return models / "tiny_clip.pt"; }
  const fs::path& tmp() const { return dir.path(); }

  // The reference preprocessing of each image file's decoded pixels, computed by torch in
  // one python call.
  std::vector<std::vector<float>> reference_preprocess(const std::vector<fs::path>& images) {
    std::string args;
    std::vector<fs::path> outs;
    for (std::size_t i = 0; i < images.size(); ++i) {
      const RawImage raw = raw_rgb(images[i], tmp() / (std::to_string(i) + ".rgb"));
      outs.push_back(tmp() / (std::to_string(i) + ".ref.f32"));
      args += " " + std::to_string(raw.width) + " " + std::to_string(raw.height) + " '" +
              raw.file.string() + "' '" + outs.back().string() + "'";
    }
    python("preprocess" + args);
    std::vector<std::vector<float>> refs;
    for (const auto& o : outs) refs.push_back(read_floats(o));
    return refs;
  }

  fs::path vocab, models;
  test::TempDir dir;
};

fs::path synthetic_image(const fs::path& dir, const std::string& name, int w, int h) {
  Image img;
  img.width = w;
  img.height = h;
  img.channels = 3;
  img.data.resize(static_cast<std::size_t>(w) * h * 3);
  // Noise (high-frequency content stresses the antialiasing filter) with a filled disc.
  std::uint32_t state = 0x9e3779b9u ^ static_cast<std::uint32_t>(w * 7919 + h);
  for (auto& v : img.data)
    v = static_cast<std::uint8_t>((state = state * 1664525u + 1013904223u) >> 24);
  const int cx = w / 3, cy = h / 2, radius = std::min(w, h) / 4;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      if ((x - cx) * (x - cx) + (y - cy) * (y - cy) <= radius * radius) {
        std::uint8_t* px = img.data.data() + (static_cast<std::size_t>(y) * w + x) * 3;
        px[0] = 90, px[1] = 200, px[2] = 20;
      }
  const fs::path p = dir / name;
  write_png(p, img);
  return p;
}

TEST_F(ClipPlumbing, PreprocessingEqualsTorchReferenceOnARealCoverPage) {
  RAR_REQUIRE_REAL_DATA(root);
  const fs::path pdf = root / "pdfs/Chair/applaro/0.pdf";
  const fs::path prefix = tmp() / "cover";
  ASSERT_EQ(test::run_command("pdftoppm -r 100 -png -f 1 -l 1 -singlefile '" + pdf.string() +
                              "' '" + prefix.string() + "'")
                .exit_code,
            0);
  const fs::path cover = prefix.string() + ".png";
  const auto mine = clip_preprocess_file(cover);
  ASSERT_EQ(mine.size(), 3u * 224 * 224);
  const double diff = max_abs_diff(mine, reference_preprocess({cover}).at(0));
  std::cout << "[ preprocess ] real cover max |C++ - torch| = " << diff << "\n";
  EXPECT_LE(diff, 1e-5);
}

TEST_F(ClipPlumbing, PreprocessingEqualsTorchReferenceForOddShapes) {
  // Landscape with an odd crop margin (297 - 224 = 73: Python rounds 36.5 to 36), portrait
  // with 227 (1.5 -> 2), a square, and one already 224 on its short side.
  std::vector<fs::path> images;
  for (auto [w, h] :
       std::vector<std::pair<int, int>>{{301, 227}, {300, 402}, {500, 500}, {224, 333}, {60, 40}})
    images.push_back(
        synthetic_image(tmp(), std::to_string(w) + "x" + std::to_string(h) + ".png", w, h));
  const auto refs = reference_preprocess(images);
  for (std::size_t i = 0; i < images.size(); ++i)
    EXPECT_LE(max_abs_diff(clip_preprocess_file(images[i]), refs[i]), 1e-5) << images[i];
}

TEST_F(ClipPlumbing, LoadsAndReturnsFinite512dVectorsBatchEqualsSingle) {
  auto clip = make_clip_embedder(model(), vocab);
  EXPECT_EQ(clip->name(), "clip");
  EXPECT_EQ(clip->dim(), 512);
  EXPECT_TRUE(clip->supports_text());
  const fs::path a = synthetic_image(tmp(), "a.png", 320, 240);
  const fs::path b = synthetic_image(tmp(), "b.png", 200, 300);
  const auto batch = clip->embed_images({a, b});
  ASSERT_EQ(batch.size(), 2u);
  for (const auto& v : batch) {
    ASSERT_EQ(v.size(), 512u);
    for (float x : v) ASSERT_TRUE(std::isfinite(x));
  }
  EXPECT_LE(max_abs_diff(batch[0], clip->embed_images({a}).at(0)), 1e-5);
  EXPECT_LE(max_abs_diff(batch[1], clip->embed_images({b}).at(0)), 1e-5);
  EXPECT_GT(max_abs_diff(batch[0], batch[1]), 1e-3);  // different inputs, different vectors

  const auto texts = clip->embed_texts({"A Chair assembly manual cover page", "a diagram"});
  ASSERT_EQ(texts.size(), 2u);
  ASSERT_EQ(texts[0].size(), 512u);
  EXPECT_LE(max_abs_diff(texts[1], clip->embed_texts({"a diagram"}).at(0)), 1e-5);
  EXPECT_GT(max_abs_diff(texts[0], texts[1]), 1e-3);
}

TEST_F(ClipPlumbing, EmbeddingsEqualTheModelRunInPython) {
  // The C++ path (decode, preprocess, tokenize, batch, run) against python running the same
  // TorchScript file on the python-preprocessed image and the C++ token ids.
  auto clip = make_clip_embedder(model(), vocab);
  const fs::path img = synthetic_image(tmp(), "e.png", 400, 300);
  const RawImage raw = raw_rgb(img, tmp() / "e.rgb");
  const auto ids = ClipTokenizer::load(vocab).tokenize("a diagram");
  write_raw(tmp() / "e.i64", ids.data(), ids.size());
  python("encode '" + model().string() + "' " + std::to_string(raw.width) + " " +
         std::to_string(raw.height) + " '" + raw.file.string() + "' '" +
         (tmp() / "e.i64").string() + "' '" + (tmp() / "e.out").string() + "'");
  const auto out = read_floats(tmp() / "e.out");
  ASSERT_EQ(out.size(), 1024u);
  EXPECT_LE(max_abs_diff(clip->embed_images({img}).at(0), {out.begin(), out.begin() + 512}), 1e-4);
  EXPECT_LE(max_abs_diff(clip->embed_texts({"a diagram"}).at(0), {out.begin() + 512, out.end()}),
            1e-4);
}

TEST_F(ClipPlumbing, CheckpointHashIsKeptInTheWorkDirUntilTheFileChanges) {
  const fs::path copy = tmp() / "model.pt";
  fs::copy_file(model(), copy);
  const fs::path work = tmp() / "work";
  const std::string sha = sha256_file(copy);
  EXPECT_NE(make_clip_embedder(copy, vocab, work)->fingerprint().find(sha), std::string::npos);
  const fs::path cache = work / "file-hashes.json";
  ASSERT_TRUE(fs::exists(cache));
  // A fake hash put in the cache is used while size, mtime and inode are unchanged: the
  // checkpoint was not hashed again.
  const std::string fake(64, 'f');
  std::string text = read_file(cache);
  ASSERT_NE(text.find(sha), std::string::npos);
  text.replace(text.find(sha), sha.size(), fake);
  write_file_atomic(cache, text);
  EXPECT_NE(make_clip_embedder(copy, vocab, work)->fingerprint().find(fake), std::string::npos);
  // Touched: hashed again, and the cache corrected.
  fs::last_write_time(copy, fs::last_write_time(copy) + std::chrono::seconds(1));
  EXPECT_NE(make_clip_embedder(copy, vocab, work)->fingerprint().find(sha), std::string::npos);
  EXPECT_EQ(read_file(cache).find(fake), std::string::npos);
  // Without a work dir nothing is cached.
  EXPECT_NE(make_clip_embedder(copy, vocab)->fingerprint().find(sha), std::string::npos);
}

TEST_F(ClipPlumbing, TextEmbeddingsAreKeptInTheWorkDirForTheirCheckpoint) {
  const fs::path work = tmp() / "work";
  const auto fresh = make_clip_embedder(model(), vocab)->embed_texts({"a diagram", "a chair"});
  const auto first = make_clip_embedder(model(), vocab, work)->embed_texts({"a diagram"});
  EXPECT_LE(max_abs_diff(first.at(0), fresh.at(0)), 1e-6);
  fs::path cache;
  for (const auto& e : fs::directory_iterator(work / "retrieval"))
    if (e.path().filename().string().rfind("clip-texts-", 0) == 0) cache = e.path();
  ASSERT_FALSE(cache.empty());
  // A value planted in the cache is what a second embedder returns: it did not encode.
  auto j = nlohmann::json::parse(read_file(cache));
  ASSERT_EQ(j["texts"].size(), 1u);
  j["texts"][0]["vector"][0] = 123.0;
  write_file_atomic(cache, j.dump());
  const auto clip = make_clip_embedder(model(), vocab, work);
  const auto again = clip->embed_texts({"a diagram", "a chair", "a diagram"});
  ASSERT_EQ(again.size(), 3u);
  EXPECT_EQ(again[0][0], 123.0f);
  EXPECT_EQ(again[2], again[0]);
  EXPECT_LE(max_abs_diff(again[1], fresh.at(1)), 1e-6);  // the new text was encoded
  EXPECT_EQ(clip->dim(), 512);
  // A cache written for another checkpoint is not used.
  j = nlohmann::json::parse(read_file(cache));
  j["embedder"] = "clip-torchscript-other";
  write_file_atomic(cache, j.dump());
  EXPECT_LE(max_abs_diff(make_clip_embedder(model(), vocab, work)->embed_texts({"a diagram"}).at(0),
                         fresh.at(0)),
            1e-6);
}

void expect_checkpoint_error(const fs::path& model, const fs::path& vocab,
                             const std::string& what) {
  try {
    make_clip_embedder(model, vocab);
    ADD_FAILURE() << "no error for " << model;
  } catch (const std::runtime_error& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("--clip-model"), std::string::npos) << msg;
    EXPECT_NE(msg.find("tools/fetch-clip.sh"), std::string::npos) << msg;
    EXPECT_NE(msg.find(what), std::string::npos) << msg;
  }
}

TEST_F(ClipPlumbing, BadCheckpointsNameTheFlagAndTheFetchScript) {
  expect_checkpoint_error(tmp() / "absent.pt", vocab, "does not exist");
  write_file_atomic(tmp() / "garbage.pt", "this is not a zip archive");
  expect_checkpoint_error(tmp() / "garbage.pt", vocab, "not a TorchScript archive");
  expect_checkpoint_error(models / "no_methods.pt", vocab, "has no method encode_image");
  expect_checkpoint_error({}, vocab, "no CLIP checkpoint");
}

TEST_F(ClipPlumbing, ClipRetrieverWithTextQueryKeepsFiltersAndExclusion) {
  Corpus corpus;
  for (const auto& [cat, name] : std::vector<std::pair<std::string, std::string>>{
           {"Chair", "x"}, {"Chair", "y"}, {"Chair", "z"}, {"Table", "w"}}) {
    ItemDocument d;
    d.id = cat + "/" + name;
    d.category = cat;
    d.name = name;
    d.page_count = 2;
    d.cover_image = synthetic_image(tmp(), name + "_cover.png", 180, 250);
    corpus.push_back(d);
  }
  RetrievalOptions o;
  o.method = "clip";
  o.clip_model = model();
  o.clip_vocab = vocab;
  auto r = make_retriever(corpus, o);
  EXPECT_EQ(r->query_for(corpus[0]), "A Chair assembly manual cover page");
  const auto hits = r->retrieve(corpus[0], 5);
  ASSERT_EQ(hits.size(), 2u);
  for (const auto& h : hits) {
    EXPECT_NE(h.id, "Chair/x");
    EXPECT_EQ(h.id.rfind("Chair/", 0), 0u);
  }
  EXPECT_LE(hits[0].distance, hits[1].distance);
}

}  // namespace
}  // namespace rar
