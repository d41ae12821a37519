// Okapi BM25 and its tokenizer. Small enough to own: the corpus is ~100 short documents,
// and owning it lets the tests check every score against a hand computation.
#include <unicode/normalizer2.h>
#include <unicode/uchar.h>
#include <unicode/unistr.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <unordered_map>

#include "rar/retrieval.hpp"

namespace rar {

std::vector<std::string> bm25_tokenize(const std::string& text) {
  // Compatibility decomposition splits "Ö" into "O" + combining diaeresis; dropping the
  // marks folds accented product names onto their ASCII spelling.
  UErrorCode status = U_ZERO_ERROR;
  const icu::Normalizer2* nfkd = icu::Normalizer2::getNFKDInstance(status);
  if (U_FAILURE(status)) throw std::runtime_error("ICU: NFKD normalizer unavailable");
  icu::UnicodeString decomposed = nfkd->normalize(icu::UnicodeString::fromUTF8(text), status);
  if (U_FAILURE(status)) throw std::runtime_error("ICU: cannot normalize text");

  std::vector<std::string> tokens;
  icu::UnicodeString current;
  auto flush = [&] {
    if (current.isEmpty()) return;
    std::string utf8;
    current.toUTF8String(utf8);
    tokens.push_back(std::move(utf8));
    current.remove();
  };
  for (int32_t i = 0; i < decomposed.length();) {
    const UChar32 c = decomposed.char32At(i);
    i += U16_LENGTH(c);
    if (u_charType(c) == U_NON_SPACING_MARK) continue;  // accents inside a word
    if (u_isalnum(c)) {
      current.append(u_tolower(c));
    } else {
      flush();
    }
  }
  flush();
  return tokens;
}

struct Bm25Index::Impl {
  double k1 = 1.5, b = 0.75;
  double avgdl = 0;
  std::vector<std::size_t> lengths;
  std::vector<std::unordered_map<std::string, int>> tf;  // per document
  std::unordered_map<std::string, int> df;
};

Bm25Index::Bm25Index(std::vector<std::vector<std::string>> docs, double k1, double b) {
  if (!(k1 >= 0)) throw std::invalid_argument("BM25: k1 must be >= 0");
  if (!(b >= 0 && b <= 1)) throw std::invalid_argument("BM25: b must be in [0, 1]");
  auto impl = std::make_shared<Impl>();
  impl->k1 = k1;
  impl->b = b;
  std::size_t total = 0;
  for (const auto& doc : docs) {
    std::unordered_map<std::string, int> counts;
    for (const auto& t : doc) ++counts[t];
    for (const auto& [term, _] : counts) ++impl->df[term];
    impl->lengths.push_back(doc.size());
    total += doc.size();
    impl->tf.push_back(std::move(counts));
  }
  impl->avgdl = docs.empty() ? 0 : static_cast<double>(total) / docs.size();
  impl_ = std::move(impl);
}

std::size_t Bm25Index::size() const { return impl_->lengths.size(); }

double Bm25Index::idf(const std::string& term) const {
  const double n = static_cast<double>(size());
  const auto it = impl_->df.find(term);
  const double df = it == impl_->df.end() ? 0 : it->second;
  return std::log(1.0 + (n - df + 0.5) / (df + 0.5));
}

double Bm25Index::score(const std::vector<std::string>& query, std::size_t doc) const {
  const Impl& m = *impl_;
  if (doc >= m.lengths.size()) throw std::out_of_range("BM25: document index out of range");
  // An empty corpus (avgdl 0) has no matches, so the length ratio is never used then.
  const double length_ratio = m.avgdl > 0 ? m.lengths[doc] / m.avgdl : 0;
  const double norm = m.k1 * (1 - m.b + m.b * length_ratio);
  double s = 0;
  for (const auto& term : query) {
    const auto it = m.tf[doc].find(term);
    if (it == m.tf[doc].end()) continue;
    const double f = it->second;
    s += idf(term) * f * (m.k1 + 1) / (f + norm);
  }
  return s;
}

std::vector<std::pair<std::size_t, double>> Bm25Index::rank(
    const std::vector<std::string>& query) const {
  std::vector<std::pair<std::size_t, double>> ranked;
  ranked.reserve(size());
  for (std::size_t d = 0; d < size(); ++d) ranked.emplace_back(d, score(query, d));
  std::stable_sort(ranked.begin(), ranked.end(),
                   [](const auto& x, const auto& y) { return x.second > y.second; });
  return ranked;
}

}  // namespace rar
