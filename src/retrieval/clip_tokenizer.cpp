// CLIP's byte-level BPE text tokenizer (OpenAI CLIP simple_tokenizer.py), written from its
// description: clean the text, split it with CLIP's pre-tokenizer pattern, map each word's
// UTF-8 bytes to printable code points, apply the merges in rank order with "</w>" on the
// last symbol, and look the symbols up in the 49408-entry vocabulary.
#include <unicode/locid.h>
#include <unicode/normalizer2.h>
#include <unicode/uchar.h>
#include <unicode/unistr.h>
#include <zlib.h>

#include <array>
#include <cstdlib>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <unordered_map>

#include "rar/retrieval.hpp"

namespace rar {
namespace {

constexpr int kMergesUsed = 49152 - 256 - 2;  // the reference's merges[1 : 49152-256-2+1]
const char* const kStartText = "<|startoftext|>";
const char* const kEndText = "<|endoftext|>";

std::string utf8_of(UChar32 c) {
  std::string out;
  icu::UnicodeString(c).toUTF8String(out);
  return out;
}

// GPT-2's byte -> printable code point table: printable Latin-1 bytes map to themselves,
// the other 68 bytes to U+0100.. in byte order.
std::array<std::string, 256> byte_encoder() {
  std::array<bool, 256> printable{};
  for (int b = '!'; b <= '~'; ++b) printable[b] = true;
  for (int b = 0xA1; b <= 0xAC; ++b) printable[b] = true;
  for (int b = 0xAE; b <= 0xFF; ++b) printable[b] = true;
  std::array<std::string, 256> table;
  int next = 256;
  for (int b = 0; b < 256; ++b) table[b] = utf8_of(printable[b] ? b : next++);
  return table;
}

// The vocabulary's first 256 entries follow the reference's dict order: printable bytes
// in byte order, then the remapped ones.
std::vector<int> byte_vocab_order() {
  std::vector<int> order;
  auto printable = [](int b) {
    return (b >= '!' && b <= '~') || (b >= 0xA1 && b <= 0xAC) || (b >= 0xAE && b <= 0xFF);
  };
  for (int b = 0; b < 256; ++b)
    if (printable(b)) order.push_back(b);
  for (int b = 0; b < 256; ++b)
    if (!printable(b)) order.push_back(b);
  return order;
}

std::string read_gzip(const std::filesystem::path& path) {
  if (!std::filesystem::exists(path))
    throw std::runtime_error("CLIP vocabulary " + path.string() +
                             " does not exist (give --clip-vocab or $RAR_CLIP_VOCAB; "
                             "tools/fetch-clip.sh puts a copy in ./rar-clip)");
  gzFile f = gzopen(path.c_str(), "rb");
  if (!f) throw std::runtime_error("CLIP vocabulary " + path.string() + ": cannot open");
  std::string out;
  std::array<char, 1 << 16> buf;
  int n;
  while ((n = gzread(f, buf.data(), buf.size())) > 0) out.append(buf.data(), n);
  int err = 0;
  const char* msg = gzerror(f, &err);
  const std::string error = err < 0 ? msg : "";
  gzclose(f);
  if (!error.empty())
    throw std::runtime_error("CLIP vocabulary " + path.string() + ": not a gzip file (" + error +
                             ")");
  return out;
}

bool is_letter(UChar32 c) { return (U_GET_GC_MASK(c) & U_GC_L_MASK) != 0; }
bool is_number(UChar32 c) { return (U_GET_GC_MASK(c) & U_GC_N_MASK) != 0; }
bool is_space(UChar32 c) { return u_isUWhiteSpace(c); }

// The part of ftfy.fix_text that matters for clean input: NFC, straight quotes, Latin
// ligatures spelled out. (Mojibake repair is not attempted.)
icu::UnicodeString fix_text(const icu::UnicodeString& in) {
  UErrorCode status = U_ZERO_ERROR;
  const icu::Normalizer2* nfc = icu::Normalizer2::getNFCInstance(status);
  icu::UnicodeString s = U_SUCCESS(status) ? nfc->normalize(in, status) : in;
  if (U_FAILURE(status)) s = in;
  icu::UnicodeString out;
  for (int32_t i = 0; i < s.length();) {
    const UChar32 c = s.char32At(i);
    i += U16_LENGTH(c);
    switch (c) {
      case 0x2018:
      case 0x2019:
      case 0x201A:
      case 0x201B:
        out.append(UChar32('\''));
        break;
      case 0x201C:
      case 0x201D:
      case 0x201E:
      case 0x201F:
        out.append(UChar32('"'));
        break;
      case 0xFB00:
        out.append("ff");
        break;
      case 0xFB01:
        out.append("fi");
        break;
      case 0xFB02:
        out.append("fl");
        break;
      case 0xFB03:
        out.append("ffi");
        break;
      case 0xFB04:
        out.append("ffl");
        break;
      case 0xFB05:
      case 0xFB06:
        out.append("st");
        break;
      default:
        out.append(c);
    }
  }
  return out;
}

// html.unescape for numeric references and the common named ones.
icu::UnicodeString html_unescape(const icu::UnicodeString& s) {
  static const std::unordered_map<std::string, UChar32> named = {
      {"amp", '&'},      {"lt", '<'},        {"gt", '>'},       {"quot", '"'},
      {"apos", '\''},    {"nbsp", 0xA0},     {"copy", 0xA9},    {"reg", 0xAE},
      {"trade", 0x2122}, {"hellip", 0x2026}, {"ndash", 0x2013}, {"mdash", 0x2014},
      {"lsquo", 0x2018}, {"rsquo", 0x2019},  {"ldquo", 0x201C}, {"rdquo", 0x201D},
      {"deg", 0xB0},     {"times", 0xD7},    {"auml", 0xE4},    {"ouml", 0xF6},
      {"uuml", 0xFC},    {"aring", 0xE5},    {"Auml", 0xC4},    {"Ouml", 0xD6},
      {"Uuml", 0xDC},    {"Aring", 0xC5},    {"eacute", 0xE9}};
  icu::UnicodeString out;
  for (int32_t i = 0; i < s.length();) {
    if (s[i] == '&') {
      const int32_t semi = s.indexOf(UChar(';'), i + 1);
      if (semi > i + 1 && semi - i <= 12) {
        std::string body;
        s.tempSubString(i + 1, semi - i - 1).toUTF8String(body);
        long code = -1;
        if (body[0] == '#') {
          const bool hex = body.size() > 1 && (body[1] == 'x' || body[1] == 'X');
          const std::string digits = body.substr(hex ? 2 : 1);
          char* end = nullptr;
          if (!digits.empty()) code = std::strtol(digits.c_str(), &end, hex ? 16 : 10);
          if (!end || *end != '\0' || code <= 0 || code > 0x10FFFF) code = -1;
        } else if (auto it = named.find(body); it != named.end()) {
          code = it->second;
        }
        if (code >= 0) {
          out.append(static_cast<UChar32>(code));
          i = semi + 1;
          continue;
        }
      }
    }
    out.append(s[i]);
    ++i;
  }
  return out;
}

// whitespace_clean(basic_clean(text)).lower(): runs of white space become one space and
// the ends are stripped.
icu::UnicodeString clean(const std::string& text) {
  icu::UnicodeString s = html_unescape(html_unescape(fix_text(icu::UnicodeString::fromUTF8(text))));
  icu::UnicodeString out;
  bool pending_space = false;
  for (int32_t i = 0; i < s.length();) {
    const UChar32 c = s.char32At(i);
    i += U16_LENGTH(c);
    if (is_space(c)) {
      pending_space = !out.isEmpty();
      continue;
    }
    if (pending_space) out.append(UChar32(' '));
    pending_space = false;
    out.append(c);
  }
  return out.toLower(icu::Locale::getRoot());
}

// CLIP's pre-tokenizer, as a scanner equivalent to the alternation (first alternative that
// matches at each position wins):
//   <|startoftext|> | <|endoftext|> | 's|'t|'re|'ve|'m|'ll|'d | \p{L}+ | \p{N} |
//   [^\s\p{L}\p{N}]+
std::vector<std::string> pre_tokenize(const icu::UnicodeString& s) {
  static const std::array<const char*, 7> contractions = {"'s", "'t",  "'re", "'ve",
                                                          "'m", "'ll", "'d"};
  std::vector<std::string> words;
  auto emit = [&](int32_t from, int32_t to) {
    std::string w;
    s.tempSubStringBetween(from, to).toUTF8String(w);
    words.push_back(std::move(w));
  };
  auto starts_with = [&](int32_t at, const char* lit) {
    return s.compare(at, static_cast<int32_t>(std::char_traits<char>::length(lit)),
                     icu::UnicodeString(lit)) == 0;
  };
  for (int32_t i = 0; i < s.length();) {
    const UChar32 c = s.char32At(i);
    const int32_t next = i + U16_LENGTH(c);
    if (starts_with(i, kStartText) || starts_with(i, kEndText)) {
      const int32_t len = starts_with(i, kStartText) ? 15 : 13;
      emit(i, i + len);
      i += len;
      continue;
    }
    if (c == '\'') {
      bool matched = false;
      for (const char* con : contractions) {
        const int32_t len = static_cast<int32_t>(std::char_traits<char>::length(con));
        if (starts_with(i, con)) {
          emit(i, i + len);
          i += len;
          matched = true;
          break;
        }
      }
      if (matched) continue;
    }
    int32_t j = next;
    if (is_letter(c)) {
      while (j < s.length() && is_letter(s.char32At(j))) j += U16_LENGTH(s.char32At(j));
      emit(i, j);
    } else if (is_number(c)) {
      emit(i, next);
    } else if (!is_space(c)) {
      while (j < s.length()) {
        const UChar32 d = s.char32At(j);
        if (is_space(d) || is_letter(d) || is_number(d)) break;
        j += U16_LENGTH(d);
      }
      emit(i, j);
    }
    i = j;
  }
  return words;
}

}  // namespace

struct ClipTokenizer::Impl {
  std::array<std::string, 256> byte_encoder;
  std::unordered_map<std::string, int> byte_decoder;  // symbol -> byte
  std::unordered_map<std::string, int> bpe_ranks;     // "first second" -> rank
  std::unordered_map<std::string, int> encoder;
  std::vector<std::string> decoder;

  // Splits an encoded word into symbols and merges the best-ranked adjacent pair, all of
  // its non-overlapping occurrences left to right, until no pair has a rank.
  std::vector<std::string> bpe(const std::vector<std::string>& chars) const {
    std::vector<std::string> word = chars;
    word.back() += "</w>";
    while (word.size() > 1) {
      int best = std::numeric_limits<int>::max();
      std::size_t best_at = 0;
      for (std::size_t i = 0; i + 1 < word.size(); ++i) {
        const auto it = bpe_ranks.find(word[i] + " " + word[i + 1]);
        if (it != bpe_ranks.end() && it->second < best) {
          best = it->second;
          best_at = i;
        }
      }
      if (best == std::numeric_limits<int>::max()) break;
      const std::string first = word[best_at], second = word[best_at + 1];
      std::vector<std::string> merged;
      for (std::size_t i = 0; i < word.size();) {
        if (i + 1 < word.size() && word[i] == first && word[i + 1] == second) {
          merged.push_back(first + second);
          i += 2;
        } else {
          merged.push_back(word[i]);
          ++i;
        }
      }
      word = std::move(merged);
    }
    return word;
  }
};

ClipTokenizer ClipTokenizer::load(const std::filesystem::path& vocab_gz) {
  const std::string text = read_gzip(vocab_gz);
  auto impl = std::make_shared<Impl>();
  impl->byte_encoder = byte_encoder();
  for (int b = 0; b < 256; ++b) impl->byte_decoder[impl->byte_encoder[b]] = b;

  std::vector<std::string> merges;
  std::istringstream lines(text);
  std::string line;
  std::getline(lines, line);  // header ("#version: 0.2")
  while (static_cast<int>(merges.size()) < kMergesUsed && std::getline(lines, line)) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    const auto space = line.find(' ');
    if (space == std::string::npos || space == 0 || line.find(' ', space + 1) != std::string::npos)
      throw std::runtime_error("CLIP vocabulary " + vocab_gz.string() + ": line " +
                               std::to_string(merges.size() + 2) + " is not a merge \"A B\": \"" +
                               line + "\"");
    merges.push_back(line);
  }
  if (static_cast<int>(merges.size()) < kMergesUsed)
    throw std::runtime_error("CLIP vocabulary " + vocab_gz.string() + ": has " +
                             std::to_string(merges.size()) + " merges, CLIP uses " +
                             std::to_string(kMergesUsed));

  auto& vocab = impl->decoder;
  for (int b : byte_vocab_order()) vocab.push_back(impl->byte_encoder[b]);
  for (int i = 0; i < 256; ++i) vocab.push_back(vocab[i] + "</w>");
  for (std::size_t r = 0; r < merges.size(); ++r) {
    impl->bpe_ranks.emplace(merges[r], static_cast<int>(r));
    std::string joined = merges[r];
    joined.erase(joined.find(' '), 1);
    vocab.push_back(joined);
  }
  vocab.push_back(kStartText);
  vocab.push_back(kEndText);
  for (std::size_t id = 0; id < vocab.size(); ++id)
    impl->encoder.emplace(vocab[id], static_cast<int>(id));

  ClipTokenizer t;
  t.impl_ = std::move(impl);
  return t;
}

std::vector<int> ClipTokenizer::encode(const std::string& text) const {
  const Impl& m = *impl_;
  std::vector<int> ids;
  for (const std::string& word : pre_tokenize(clean(text))) {
    if (word == kStartText || word == kEndText) {
      ids.push_back(word == kStartText ? kStartOfText : kEndOfText);
      continue;
    }
    std::vector<std::string> chars;
    for (unsigned char byte : word) chars.push_back(m.byte_encoder[byte]);
    for (const std::string& symbol : m.bpe(chars)) {
      const auto it = m.encoder.find(symbol);
      // Every merge result and every byte symbol is in the vocabulary by construction.
      if (it == m.encoder.end()) throw std::logic_error("CLIP BPE: symbol not in vocabulary");
      ids.push_back(it->second);
    }
  }
  return ids;
}

std::vector<std::int64_t> ClipTokenizer::tokenize(const std::string& text) const {
  std::vector<std::int64_t> tokens(kContextLength, 0);
  const std::vector<int> ids = encode(text);
  tokens[0] = kStartOfText;
  const std::size_t body = std::min<std::size_t>(ids.size(), kContextLength - 2);
  std::copy(ids.begin(), ids.begin() + body, tokens.begin() + 1);
  tokens[body + 1] = kEndOfText;
  return tokens;
}

std::string ClipTokenizer::decode(const std::vector<int>& ids) const {
  const Impl& m = *impl_;
  std::string symbols;
  for (int id : ids) {
    if (id < 0 || id >= static_cast<int>(m.decoder.size()))
      throw std::out_of_range("CLIP token id " + std::to_string(id) + " out of range");
    symbols += m.decoder[id];
  }
  std::string bytes;
  const icu::UnicodeString u = icu::UnicodeString::fromUTF8(symbols);
  for (int32_t i = 0; i < u.length();) {
    const UChar32 c = u.char32At(i);
    i += U16_LENGTH(c);
    const auto it = m.byte_decoder.find(utf8_of(c));
    if (it != m.byte_decoder.end()) bytes.push_back(static_cast<char>(it->second));
  }
  std::string out;
  for (std::size_t pos = 0;;) {
    const auto w = bytes.find("</w>", pos);
    out += bytes.substr(pos, w == std::string::npos ? std::string::npos : w - pos);
    if (w == std::string::npos) break;
    out += ' ';
    pos = w + 4;
  }
  return out;
}

}  // namespace rar
