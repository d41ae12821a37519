// rar-eval tokenize TEXT...: CLIP token ids of each text, for debugging and for checking
// against the reference tokenizer.
#include <iostream>

#include "cli/commands.hpp"
#include "rar/retrieval.hpp"

namespace rar::cli {

void add_tokenize_command(CLI::App& app, GlobalOptions&) {
  struct Options {
    std::vector<std::string> texts;
    std::filesystem::path vocab;
  };
  auto o = std::make_shared<Options>();
  CLI::App* cmd = app.add_subcommand(
      "tokenize",
      "Print the CLIP token ids of each TEXT, one JSON array per line (without the\n"
      "start/end tokens and padding)");
  cmd->add_option("text", o->texts, "Texts to tokenize")->required();
  cmd->add_option("--clip-vocab", o->vocab,
                  "CLIP BPE merges (bpe_simple_vocab_16e6.txt.gz; default $RAR_CLIP_VOCAB, "
                  "else ./rar-clip/ from tools/fetch-clip.sh)")
      ->type_name("FILE");
  cmd->callback([o] {
    const ClipTokenizer tok =
        ClipTokenizer::load(o->vocab.empty() ? default_clip_vocab_path() : o->vocab);
    for (const std::string& text : o->texts) {
      std::string line = "[";
      for (int id : tok.encode(text)) line += (line.size() > 1 ? "," : "") + std::to_string(id);
      std::cout << line << "]\n";
    }
  });
}

}  // namespace rar::cli
